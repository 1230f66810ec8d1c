// asanet::inverse_warp and asanet::inverse_warp_backward on the CPU
// (docs/operators.md#inverse_warp, paper eq. 1-2): input checks (common/checks.h), output
// allocation, and the choice of the generic or AVX2 build of the kernels
// (cpu/vectorized/inverse_warp_kernels.cpp, where the method and its determinism are described).
#include <ATen/ATen.h>
#include <torch/library.h>

#include <array>

#include "common/checks.h"
#include "common/cpu_dispatch.h"
#include "cpu/vectorized/inverse_warp_kernels.h"

namespace asanet {
namespace {

// K and K^-1 per batch element as (B, 18) float64 (K^-1 computed in double precision).
at::Tensor camera_table(const at::Tensor& K, int64_t batch) {
  const at::Tensor k = K.to(at::kDouble).expand({batch, 3, 3}).contiguous();
  return at::cat({k.reshape({batch, 9}), at::linalg_inv(k).reshape({batch, 9})}, 1).contiguous();
}

const cpu::WarpKernels& warp_kernels_for_this_cpu() {
  static const cpu::WarpKernels kernels = cpu::choose_kernels(ASANET_KERNEL_BUILDS(warp_kernels));
  return kernels;
}

std::tuple<at::Tensor, at::Tensor, at::Tensor, at::Tensor> inverse_warp_cpu(
    const at::Tensor& src_in, const at::Tensor& depth_in, const at::Tensor& K_in,
    const at::Tensor& src_T_tgt_in, c10::string_view padding_mode) {
  // Checks first: a bad (e.g. expanded, huge) input must not be copied out before it is refused.
  constexpr const char* op = "asanet.inverse_warp";
  const bool border = cpu::check_warp_inputs(op, src_in, depth_in, K_in, src_T_tgt_in, padding_mode);
  const int64_t batch = src_in.size(0), height = src_in.size(2), width = src_in.size(3);
  const at::Tensor src = src_in.contiguous(), depth = depth_in.contiguous();
  const at::Tensor K = K_in.contiguous(), src_T_tgt = src_T_tgt_in.contiguous();
  at::Tensor warped = at::empty_like(src);
  at::Tensor coords = at::empty({batch, 2, height, width}, src.options());
  at::Tensor z = at::empty({batch, 1, height, width}, src.options());
  at::Tensor valid = at::empty({batch, 1, height, width}, src.options());
  warp_kernels_for_this_cpu().forward(src, depth, camera_table(K, batch), src_T_tgt, border, warped, coords, z, valid);
  return {warped, coords, z, valid};
}

std::tuple<at::Tensor, at::Tensor, at::Tensor> inverse_warp_backward_cpu(
    const at::Tensor& grad_warped_in, const at::Tensor& grad_coords_in, const at::Tensor& grad_z_in,
    const at::Tensor& src_in, const at::Tensor& depth_in, const at::Tensor& K_in,
    const at::Tensor& src_T_tgt_in, c10::string_view padding_mode, std::array<bool, 3> output_mask) {
  constexpr const char* op = "asanet.inverse_warp_backward";
  const bool border = cpu::check_warp_inputs(op, src_in, depth_in, K_in, src_T_tgt_in, padding_mode);
  const int64_t batch = src_in.size(0), height = src_in.size(2), width = src_in.size(3);
  // An empty gradient stands for zeros (an output that the loss does not use).
  if (grad_warped_in.numel() > 0) {
    cpu::check_gradient(op, "grad_warped", grad_warped_in, src_in.sizes(), "src", src_in, "(the shape of warped)");
  }
  if (grad_coords_in.numel() > 0) {
    cpu::check_gradient(op, "grad_coords", grad_coords_in, {batch, 2, height, width}, "src", src_in,
                        "(the shape of coords, (B, 2, H, W))");
  }
  if (grad_z_in.numel() > 0) {
    cpu::check_gradient(op, "grad_z", grad_z_in, depth_in.sizes(), "src", src_in, "(the shape of z, (B, 1, H, W))");
  }
  const at::Tensor src = src_in.contiguous(), depth = depth_in.contiguous();
  const at::Tensor K = K_in.contiguous(), src_T_tgt = src_T_tgt_in.contiguous();
  const at::Tensor grad_warped = grad_warped_in.contiguous(), grad_coords = grad_coords_in.contiguous();
  const at::Tensor grad_z = grad_z_in.contiguous();
  const auto [need_src, need_depth, need_pose] = output_mask;
  at::Tensor grad_src = need_src ? at::empty_like(src) : at::empty({0}, src.options());
  at::Tensor grad_depth = need_depth ? at::empty_like(depth) : at::empty({0}, src.options());
  at::Tensor grad_pose = need_pose ? at::empty_like(src_T_tgt) : at::empty({0}, src.options());
  if (need_src || need_depth || need_pose) {
    // Undefined tensors tell the kernel which gradients to skip.
    warp_kernels_for_this_cpu().backward(grad_warped, grad_coords, grad_z, src, depth, camera_table(K, batch),
                                         src_T_tgt, border, need_src ? grad_src : at::Tensor(),
                                         need_depth ? grad_depth : at::Tensor(), need_pose ? grad_pose : at::Tensor());
  }
  return {grad_src, grad_depth, grad_pose};
}

}  // namespace

TORCH_LIBRARY_IMPL(asanet, CPU, m) {
  m.impl("inverse_warp", &inverse_warp_cpu);
  m.impl("inverse_warp_backward", &inverse_warp_backward_cpu);
}

}  // namespace asanet
