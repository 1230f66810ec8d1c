// Entry points of the motion_field_pose CPU kernels (docs/operators.md#motion_field_pose), built
// once per CPU capability like ssim_kernels.h; csrc/ops/cpu/motion_field_pose.cpp checks the
// inputs, allocates the outputs and calls the copy for this CPU (cpu/kernel_tables.h).
//
// residual: (B, 6, H, W) contiguous; src_T_tgt: (B, 3, 4) contiguous (the rows [R | t]); one
// floating dtype.
// forward  -> pose (B, H, W, 3, 4) contiguous.
// backward <- grad (B, H, W, 3, 4) contiguous; -> grad_residual (B, 6, H, W) and
//             grad_src_T_tgt (B, 3, 4), contiguous, each only if defined.
#pragma once

#include <ATen/core/Tensor.h>

namespace asanet::cpu {

struct MotionFieldPoseKernels {
  void (*forward)(const at::Tensor& residual, const at::Tensor& src_T_tgt, const at::Tensor& pose);
  void (*backward)(const at::Tensor& grad, const at::Tensor& residual, const at::Tensor& src_T_tgt,
                   const at::Tensor& grad_residual, const at::Tensor& grad_src_T_tgt);
};

namespace DEFAULT {
MotionFieldPoseKernels motion_field_pose_kernels();
}  // namespace DEFAULT
#ifdef ASANET_HAVE_AVX2_UNIT
namespace AVX2 {
MotionFieldPoseKernels motion_field_pose_kernels();
}  // namespace AVX2
#endif

}  // namespace asanet::cpu
