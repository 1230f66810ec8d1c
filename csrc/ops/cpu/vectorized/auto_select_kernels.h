// Entry points of the auto_select CPU kernels (docs/operators.md#auto_select), built once per CPU
// capability like ssim_kernels.h, and for AVX-512 too; csrc/ops/cpu/auto_select.cpp checks the
// inputs, allocates the outputs and calls the copy for this CPU (cpu/kernel_tables.h).
//
// All tensors are contiguous CPU tensors; error inputs (B, S, H, W) of one floating dtype, with
// undefined tensors for the inputs not given (ge_dynamic is given exactly when pe_dynamic and
// ge_rigid are).
// forward  -> pe, auto_mask (B, 1, H, W), dynamic_mask (B, S, H, W) when pe_dynamic is given,
//             pe_index (B, 1, H, W) int64, route (B, 1, H, W) int32 (what the backward needs, see
//             auto_select_kernels.cpp) and, when ge_rigid is given, ge and ge_index likewise.
// backward <- grad_pe (B, 1, H, W) or (B) (one value per batch element, e.g. the gradient of a
//             mean), grad_ge likewise (undefined without ge), the route, the number of sources;
//          -> grads {pe_rigid, pe_dynamic, ge_rigid, ge_dynamic} (B, S, H, W), each only if defined.
#pragma once

#include <ATen/core/Tensor.h>

#include <array>

namespace asanet::cpu {

// The most sources the kernels take: the int32 route of a pixel holds each selected source in
// 14 bits (auto_select_kernels.cpp).
constexpr int64_t kMaxAutoSelectSources = 1 << 14;

struct AutoSelectKernels {
  void (*forward)(const at::Tensor& pe_rigid, const at::Tensor& pe_identity, const at::Tensor& pe_dynamic,
                  const at::Tensor& ge_rigid, const at::Tensor& ge_dynamic, double eta, const at::Tensor& pe,
                  const at::Tensor& ge, const at::Tensor& auto_mask, const at::Tensor& dynamic_mask,
                  const at::Tensor& pe_index, const at::Tensor& ge_index, const at::Tensor& route);
  void (*backward)(const at::Tensor& grad_pe, const at::Tensor& grad_ge, const at::Tensor& route, int64_t sources,
                   const std::array<at::Tensor, 4>& grads);
};

namespace DEFAULT {
AutoSelectKernels auto_select_kernels();
}  // namespace DEFAULT
#ifdef ASANET_HAVE_AVX2_UNIT
namespace AVX2 {
AutoSelectKernels auto_select_kernels();
}  // namespace AVX2
#endif
#ifdef ASANET_HAVE_AVX512_UNIT
namespace AVX512 {
AutoSelectKernels auto_select_kernels();
}  // namespace AVX512
#endif

}  // namespace asanet::cpu
