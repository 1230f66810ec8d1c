// asanet::geometric_error and asanet::_geometric_error_backward on the CPU
// (docs/operators.md#geometric_error, paper eq. 5): input checks (common/checks.h), output
// allocation, and the choice of the generic or AVX2 build of the kernels
// (cpu/vectorized/geometric_error_kernels.cpp, where the method is described).
#include <ATen/ATen.h>
#include <torch/library.h>

#include <array>

#include "common/checks.h"
#include "cpu/kernel_tables.h"

namespace asanet::cpu {
namespace {

at::Tensor geometric_error_cpu(const at::Tensor& z, const at::Tensor& interpolated_depth) {
  check_depth_pair("asanet.geometric_error", z, interpolated_depth);
  const at::Tensor z_rows = with_contiguous_rows(z), depth_rows = with_contiguous_rows(interpolated_depth);
  at::Tensor error = at::empty(z.sizes(), z.options());
  geometric_error_kernels_for_this_cpu().forward(z_rows, depth_rows, error);
  return error;
}

std::tuple<at::Tensor, at::Tensor> geometric_error_backward_cpu(const at::Tensor& grad, const at::Tensor& z,
                                                                const at::Tensor& interpolated_depth,
                                                                std::array<bool, 2> output_mask) {
  constexpr const char* op = "asanet._geometric_error_backward";
  check_depth_pair(op, z, interpolated_depth);
  check_gradient(op, "grad", grad, z.sizes(), "z", z, "(the shape of z)");
  const at::Tensor grad_contiguous = grad.contiguous();
  const at::Tensor z_rows = with_contiguous_rows(z), depth_rows = with_contiguous_rows(interpolated_depth);
  // Gradients not asked for by output_mask come back empty and are never computed.
  at::Tensor grad_z = output_mask[0] ? at::empty(z.sizes(), z.options()) : z.new_empty({0});
  at::Tensor grad_depth = output_mask[1] ? at::empty(z.sizes(), z.options()) : z.new_empty({0});
  if (output_mask[0] || output_mask[1]) {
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
  m.impl("_geometric_error_backward", &asanet::cpu::geometric_error_backward_cpu);
}
