// asanet::geometric_error and asanet::geometric_error_backward on the CPU (SPEC §4, paper eq. 5):
// input checks for direct torch.ops calls, output allocation, and the choice of the generic or
// AVX2 build of the kernels (cpu/vectorized/geometric_error_kernels.cpp, where the method is
// described).
#include <ATen/ATen.h>
#include <torch/library.h>

#include <array>

#include "common/checks.h"
#include "common/cpu_dispatch.h"
#include "cpu/vectorized/geometric_error_kernels.h"

namespace asanet::cpu {
namespace {

const GeometricErrorKernels& geometric_error_kernels_for_this_cpu() {
  static const GeometricErrorKernels kernels = choose_kernels(ASANET_KERNEL_BUILDS(geometric_error_kernels));
  return kernels;
}

//! z and interpolated_depth: (B, 1, H, W) float32/float64 CPU tensors of one shape and dtype.
void check_depth_pair(const char* op, const at::Tensor& z, const at::Tensor& interpolated_depth) {
  TORCH_CHECK(z.dim() == 4 && z.size(1) == 1, op, ": z must have shape (B, 1, H, W), got ", z.sizes());
  TORCH_CHECK(z.scalar_type() == at::kFloat || z.scalar_type() == at::kDouble, op,
              ": z must be float32 or float64, got ", z.scalar_type());
  TORCH_CHECK(z.device().is_cpu(), op, ": z must be on the CPU, got ", z.device());
  check_same_layout(op, "interpolated_depth", interpolated_depth, "z", z);
}

at::Tensor geometric_error_cpu(const at::Tensor& z, const at::Tensor& interpolated_depth) {
  constexpr const char* op = "asanet::geometric_error";
  check_depth_pair(op, z, interpolated_depth);
  const at::Tensor z_rows = with_contiguous_rows(z), depth_rows = with_contiguous_rows(interpolated_depth);
  at::Tensor error = at::empty(z.sizes(), z.options());
  if (error.numel() > 0) geometric_error_kernels_for_this_cpu().forward(z_rows, depth_rows, error);
  return error;
}

std::tuple<at::Tensor, at::Tensor> geometric_error_backward_cpu(const at::Tensor& grad, const at::Tensor& z,
                                                                const at::Tensor& interpolated_depth,
                                                                std::array<bool, 2> output_mask) {
  constexpr const char* op = "asanet::geometric_error_backward";
  check_depth_pair(op, z, interpolated_depth);
  check_same_layout(op, "grad", grad, "z", z);
  const at::Tensor grad_contiguous = grad.contiguous();
  const at::Tensor z_rows = with_contiguous_rows(z), depth_rows = with_contiguous_rows(interpolated_depth);
  // Gradients not asked for by output_mask come back empty and are never computed.
  at::Tensor grad_z = output_mask[0] ? at::empty(z.sizes(), z.options()) : z.new_empty({0});
  at::Tensor grad_depth = output_mask[1] ? at::empty(z.sizes(), z.options()) : z.new_empty({0});
  if (z.numel() > 0 && (output_mask[0] || output_mask[1])) {
    geometric_error_kernels_for_this_cpu().backward(grad_contiguous, z_rows, depth_rows,
                                                    output_mask[0] ? grad_z : at::Tensor(),
                                                    output_mask[1] ? grad_depth : at::Tensor());
  }
  return {grad_z, grad_depth};
}

}  // namespace
}  // namespace asanet::cpu

TORCH_LIBRARY_IMPL(asanet, CPU, m) {
  m.impl("geometric_error", &asanet::cpu::geometric_error_cpu);
  m.impl("geometric_error_backward", &asanet::cpu::geometric_error_backward_cpu);
}
