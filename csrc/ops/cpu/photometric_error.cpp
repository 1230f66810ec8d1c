// CPU kernels of asanet::photometric_error and asanet::_photometric_error_backward
// (docs/operators.md#photometric_error, paper eq. 3): SSIM and L1 terms computed in one pass over
// the images, forward and backward (cpu/vectorized/ssim_kernels.cpp).
#include <ATen/ATen.h>
#include <torch/library.h>

#include <array>

#include "common/checks.h"
#include "cpu/kernel_tables.h"

namespace asanet::cpu {
namespace {

at::Tensor photometric_error_cpu(const at::Tensor& pred, const at::Tensor& target, double alpha) {
  constexpr const char* op = "asanet.photometric_error";
  check_image_pair(op, "pred", pred, "target", target);
  check_alpha(op, alpha);
  const at::Tensor pred_contiguous = with_contiguous_rows(pred), target_contiguous = with_contiguous_rows(target);
  at::Tensor error = at::empty({pred.size(0), 1, pred.size(2), pred.size(3)}, pred.options());
  ssim_kernels_for_this_cpu().photometric_error_forward(pred_contiguous, target_contiguous, alpha, error);
  return error;
}

std::tuple<at::Tensor, at::Tensor> photometric_error_backward_cpu(const at::Tensor& grad, const at::Tensor& pred,
                                                                  const at::Tensor& target, double alpha,
                                                                  std::array<bool, 2> output_mask) {
  constexpr const char* op = "asanet._photometric_error_backward";
  check_image_pair(op, "pred", pred, "target", target);
  check_alpha(op, alpha);
  check_gradient(op, "grad", grad, {pred.size(0), 1, pred.size(2), pred.size(3)}, "pred", pred,
                 "((B, 1, H, W) of pred)");
  const at::Tensor grad_contiguous = grad.contiguous();
  const at::Tensor pred_contiguous = with_contiguous_rows(pred), target_contiguous = with_contiguous_rows(target);
  // Gradients not asked for by output_mask come back empty and are never computed.
  at::Tensor grad_pred =
      output_mask[0] ? at::empty(pred.sizes(), pred.options()) : pred.new_empty({0});
  at::Tensor grad_target =
      output_mask[1] ? at::empty(target.sizes(), target.options()) : target.new_empty({0});
  if (output_mask[0] || output_mask[1]) {
    ssim_kernels_for_this_cpu().photometric_error_backward(grad_contiguous, pred_contiguous, target_contiguous,
                                                           alpha, output_mask[0] ? grad_pred : at::Tensor(),
                                                           output_mask[1] ? grad_target : at::Tensor());
  }
  return {grad_pred, grad_target};
}

}  // namespace
}  // namespace asanet::cpu

TORCH_LIBRARY_IMPL(asanet, CPU, m) {
  m.impl("photometric_error", &asanet::cpu::photometric_error_cpu);
  m.impl("_photometric_error_backward", &asanet::cpu::photometric_error_backward_cpu);
}
