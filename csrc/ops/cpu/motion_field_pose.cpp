// asanet::motion_field_pose and asanet::_motion_field_pose_backward on the CPU
// (docs/operators.md#motion_field_pose, paper §3.3): input checks (common/checks.h), output
// allocation, and the choice of the generic or AVX2 build of the kernels
// (cpu/vectorized/motion_field_pose_kernels.cpp, where the method is described).
#include <ATen/ATen.h>
#include <torch/library.h>

#include <array>

#include "common/checks.h"
#include "cpu/kernel_tables.h"

namespace asanet::cpu {
namespace {

//! The ego-motion's [R | t] rows, contiguous (B, 3, 4), of a (B, 3, 4) or (B, 4, 4) src_T_tgt.
at::Tensor ego_motion_rows(const at::Tensor& src_T_tgt) { return src_T_tgt.narrow(1, 0, 3).contiguous(); }

at::Tensor motion_field_pose_cpu(const at::Tensor& residual, const at::Tensor& src_T_tgt) {
  check_motion_field_pose_inputs("asanet.motion_field_pose", residual, src_T_tgt);
  at::Tensor pose = at::empty({residual.size(0), residual.size(2), residual.size(3), 3, 4}, residual.options());
  motion_field_pose_kernels_for_this_cpu().forward(residual.contiguous(), ego_motion_rows(src_T_tgt), pose);
  return pose;
}

std::tuple<at::Tensor, at::Tensor> motion_field_pose_backward_cpu(const at::Tensor& grad, const at::Tensor& residual,
                                                                  const at::Tensor& src_T_tgt,
                                                                  std::array<bool, 2> output_mask) {
  constexpr const char* op = "asanet._motion_field_pose_backward";
  check_motion_field_pose_inputs(op, residual, src_T_tgt);
  check_gradient(op, "grad", grad, {residual.size(0), residual.size(2), residual.size(3), 3, 4}, "residual", residual,
                 "((B, H, W, 3, 4) of residual)");
  // Gradients not asked for by output_mask come back empty and are never computed.
  at::Tensor grad_residual = output_mask[0] ? at::empty(residual.sizes(), residual.options()) : residual.new_empty({0});
  // The gradient of the rows [R | t]; that of a 4x4 ego-motion's last row (0, 0, 0, 1) is zero.
  at::Tensor grad_rows = output_mask[1] ? at::empty({residual.size(0), 3, 4}, residual.options())
                                        : residual.new_empty({0});
  if (output_mask[0] || output_mask[1]) {
    motion_field_pose_kernels_for_this_cpu().backward(grad.contiguous(), residual.contiguous(),
                                                      ego_motion_rows(src_T_tgt),
                                                      output_mask[0] ? grad_residual : at::Tensor(),
                                                      output_mask[1] ? grad_rows : at::Tensor());
  }
  if (output_mask[1] && src_T_tgt.size(1) == 4) {
    at::Tensor grad_src_T_tgt = at::zeros(src_T_tgt.sizes(), src_T_tgt.options());
    grad_src_T_tgt.narrow(1, 0, 3).copy_(grad_rows);
    return {grad_residual, grad_src_T_tgt};
  }
  return {grad_residual, grad_rows};
}

}  // namespace
}  // namespace asanet::cpu

TORCH_LIBRARY_IMPL(asanet, CPU, m) {
  m.impl("motion_field_pose", &asanet::cpu::motion_field_pose_cpu);
  m.impl("_motion_field_pose_backward", &asanet::cpu::motion_field_pose_backward_cpu);
}
