// Entry points of the inverse_warp CPU kernels (docs/operators.md#inverse_warp), built once per CPU
// capability like ssim_kernels.h; csrc/ops/cpu/inverse_warp.cpp checks the inputs, allocates the
// outputs and calls the copy for this CPU (cpu/kernel_tables.h).
//
// All tensors are CPU tensors of one floating dtype, contiguous but for the output gradients:
//   src: one or more parts (B, C_i, H, W), sampled together as the channels of one image;
//   depth (B, 1, H, W), src_T_tgt (B, 3, 4) or (B, H, W, 3, 4);
//   camera: (B, 18) float64, per batch element K (row-major 3x3) then K^-1.
// forward  -> warped: one (B, C_i, H, W) per part, coords (B, 2, H, W), z (B, 1, H, W), valid (B, 1, H, W),
//             geometric_error (B, 1, H, W): each only if defined (inverse_warp writes the first
//             four, inverse_warp_geometric warped and geometric_error, of z and the last part of
//             src, a one-channel source depth).
// backward <- grad_warped (one per part), grad_coords, grad_z, grad_geometric_error (shapes of the
//             outputs, or empty for zeros; rows contiguous, any other strides), and with
//             grad_geometric_error the forward's last part of warped, sampled_depth;
//          -> grad_src (one per part), grad_depth, grad_src_T_tgt (shapes of the inputs), each only
//             if defined.
#pragma once

#include <ATen/core/Tensor.h>

namespace asanet::cpu {

struct WarpKernels {
  void (*forward)(at::TensorList src, const at::Tensor& depth, const at::Tensor& camera, const at::Tensor& src_T_tgt,
                  bool border, at::TensorList warped, const at::Tensor& coords, const at::Tensor& z,
                  const at::Tensor& valid, const at::Tensor& geometric_error);
  void (*backward)(at::TensorList grad_warped, const at::Tensor& grad_coords, const at::Tensor& grad_z,
                   const at::Tensor& grad_geometric_error, const at::Tensor& sampled_depth, at::TensorList src, const at::Tensor& depth, const at::Tensor& camera, const at::Tensor& src_T_tgt,
                   bool border, at::TensorList grad_src, const at::Tensor& grad_depth,
                   const at::Tensor& grad_src_T_tgt);
};

namespace DEFAULT {
WarpKernels warp_kernels();
}  // namespace DEFAULT
#ifdef ASANET_HAVE_AVX2_UNIT
namespace AVX2 {
WarpKernels warp_kernels();
}  // namespace AVX2
#endif
#ifdef ASANET_HAVE_AVX512_UNIT
namespace AVX512 {
WarpKernels warp_kernels();
}  // namespace AVX512
#endif

}  // namespace asanet::cpu
