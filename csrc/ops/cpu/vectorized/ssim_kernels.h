// Entry points of the SSIM and photometric-error CPU kernels (docs/operators.md#ssim,
// docs/operators.md#photometric_error).
//
// ssim_kernels.cpp is compiled once per CPU capability (CMakeLists.txt: a generic copy with
// CPU_CAPABILITY=DEFAULT and, on x86-64, an AVX2 + FMA copy with CPU_CAPABILITY=AVX2 and an
// AVX-512 copy with CPU_CAPABILITY=AVX512); each copy
// defines these functions in its own namespace. csrc/ops/cpu/ssim.cpp picks one at run time
// (ssim_kernels_for_this_cpu) and the op wrappers call through it.
//
// All tensors are contiguous (photometric_error's pred and target: rows contiguous, batch and
// channel strides free), on the CPU, of one floating dtype (float32 or float64), already
// checked by the op wrappers; outputs are preallocated and fully overwritten (an undefined
// gradient output is skipped):
//   ssim_forward:                x, y (B, C, H, W), H, W >= 2          -> ssim (B, C, H, W)
//   ssim_backward:               grad, x, y (B, C, H, W)               -> grad_x, grad_y (B, C, H, W)
//   photometric_error_forward:   pred, target (B, C, H, W), C >= 1     -> error (B, 1, H, W)
//   photometric_error_backward:  grad (B, 1, H, W), pred, target       -> grad_pred, grad_target
//                                                                         (B, C, H, W)
#pragma once

#include <ATen/core/Tensor.h>

namespace asanet::cpu {

struct SsimKernels {
  void (*ssim_forward)(const at::Tensor& x, const at::Tensor& y, const at::Tensor& ssim);
  void (*ssim_backward)(const at::Tensor& grad, const at::Tensor& x, const at::Tensor& y,
                        const at::Tensor& grad_x, const at::Tensor& grad_y);
  void (*photometric_error_forward)(const at::Tensor& pred, const at::Tensor& target, double alpha,
                                    const at::Tensor& error);
  void (*photometric_error_backward)(const at::Tensor& grad, const at::Tensor& pred,
                                     const at::Tensor& target, double alpha,
                                     const at::Tensor& grad_pred, const at::Tensor& grad_target);
};

#define ASANET_DECLARE_SSIM_KERNELS                                                               \
  SsimKernels ssim_kernels();                                                                     \
  void ssim_forward(const at::Tensor& x, const at::Tensor& y, const at::Tensor& ssim);           \
  void ssim_backward(const at::Tensor& grad, const at::Tensor& x, const at::Tensor& y,           \
                     const at::Tensor& grad_x, const at::Tensor& grad_y);                        \
  void photometric_error_forward(const at::Tensor& pred, const at::Tensor& target, double alpha, \
                                 const at::Tensor& error);                                       \
  void photometric_error_backward(const at::Tensor& grad, const at::Tensor& pred,                \
                                  const at::Tensor& target, double alpha,                        \
                                  const at::Tensor& grad_pred, const at::Tensor& grad_target);

namespace DEFAULT {
ASANET_DECLARE_SSIM_KERNELS
}  // namespace DEFAULT
#ifdef ASANET_HAVE_AVX2_UNIT
namespace AVX2 {
ASANET_DECLARE_SSIM_KERNELS
}  // namespace AVX2
#endif
#ifdef ASANET_HAVE_AVX512_UNIT
namespace AVX512 {
ASANET_DECLARE_SSIM_KERNELS
}  // namespace AVX512
#endif

#undef ASANET_DECLARE_SSIM_KERNELS

//! The kernels for this CPU (common/cpu_dispatch.h: choose_kernels): the AVX-512 copy where it
//! was built, the CPU runs it and ATen's capability is AVX512; else the AVX2 copy where the CPU
//! has AVX2 and FMA and ATen's capability allows it (ATEN_CPU_CAPABILITY=avx2 / default pick
//! the AVX2 / the generic copy); else the generic one.
//! Defined in csrc/ops/cpu/ssim.cpp (a translation unit built without AVX2 flags).
const SsimKernels& ssim_kernels_for_this_cpu();

}  // namespace asanet::cpu
