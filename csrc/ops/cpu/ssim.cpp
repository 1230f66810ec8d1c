// asanet::ssim and asanet::_ssim_backward on the CPU (docs/operators.md#ssim): input checks, output
// allocation, and the call into the build of the SSIM kernels chosen for this CPU
// (cpu/kernel_tables.h; the kernels: cpu/vectorized/ssim_kernels.cpp).
//
// The checks (common/checks.h, shared with photometric_error.cpp) are those of the Python wrapper
// (python/asanet/ops/ssim.py), with its messages: a direct torch.ops.asanet call fails as the
// wrapper does, and the kernels only receive tensors they can handle.
#include <ATen/ATen.h>
#include <torch/library.h>

#include <array>

#include "common/checks.h"
#include "cpu/kernel_tables.h"

namespace asanet::cpu {
namespace {

at::Tensor ssim_cpu(const at::Tensor& x, const at::Tensor& y) {
  check_image_pair("asanet.ssim", "x", x, "y", y);
  const at::Tensor x_contiguous = x.contiguous(), y_contiguous = y.contiguous();
  at::Tensor ssim = at::empty_like(x_contiguous, at::MemoryFormat::Contiguous);
  ssim_kernels_for_this_cpu().ssim_forward(x_contiguous, y_contiguous, ssim);
  return ssim;
}

std::tuple<at::Tensor, at::Tensor> ssim_backward_cpu(const at::Tensor& grad, const at::Tensor& x,
                                                     const at::Tensor& y, std::array<bool, 2> output_mask) {
  constexpr const char* op = "asanet._ssim_backward";
  check_image_pair(op, "x", x, "y", y);
  check_gradient(op, "grad", grad, x.sizes(), "x", x, "(the shape of x)");
  const at::Tensor grad_contiguous = grad.contiguous();
  const at::Tensor x_contiguous = x.contiguous(), y_contiguous = y.contiguous();
  at::Tensor grad_x = output_mask[0] ? at::empty_like(x_contiguous, at::MemoryFormat::Contiguous) : x.new_empty({0});
  at::Tensor grad_y = output_mask[1] ? at::empty_like(y_contiguous, at::MemoryFormat::Contiguous) : y.new_empty({0});
  if (output_mask[0] || output_mask[1]) {
    ssim_kernels_for_this_cpu().ssim_backward(grad_contiguous, x_contiguous, y_contiguous,
                                              output_mask[0] ? grad_x : at::Tensor(),
                                              output_mask[1] ? grad_y : at::Tensor());
  }
  return {grad_x, grad_y};
}

}  // namespace

}  // namespace asanet::cpu

TORCH_LIBRARY_IMPL(asanet, CPU, m) {
  m.impl("ssim", &asanet::cpu::ssim_cpu);
  m.impl("_ssim_backward", &asanet::cpu::ssim_backward_cpu);
}
