// asanet::inverse_warp and asanet::inverse_warp_backward on the CPU (SPEC §3.1, paper eq. 1-2):
// input checks for direct torch.ops calls, output allocation, and the choice of the generic or
// AVX2 build of the kernels (cpu/vectorized/inverse_warp_kernels.cpp, where the method and its
// determinism are described).
#include <ATen/ATen.h>
#include <torch/library.h>

#include <array>
#include <cstdint>
#include <limits>
#include <string>

#include "common/cpu_dispatch.h"
#include "cpu/vectorized/inverse_warp_kernels.h"

namespace asanet {
namespace {

struct WarpShape {
  int64_t batch, height, width;
};

bool is_border(c10::string_view padding_mode) {
  TORCH_CHECK(padding_mode == "border" || padding_mode == "zeros",
              "inverse_warp: padding_mode must be 'border' or 'zeros', got '", std::string(padding_mode), "'");
  return padding_mode == "border";
}

// Shapes are checked here too (not only in Python) so that a direct torch.ops call with bad
// shapes raises instead of reading out of bounds.
WarpShape warp_shape(const at::Tensor& src, const at::Tensor& depth, const at::Tensor& K,
                     const at::Tensor& src_T_tgt) {
  TORCH_CHECK(src.dim() == 4 && src.size(2) >= 2 && src.size(3) >= 2,
              "inverse_warp: src must be (B, C, H, W) with H, W >= 2, got ", src.sizes());
  const int64_t batch = src.size(0), height = src.size(2), width = src.size(3);
  TORCH_CHECK(depth.sizes() == at::IntArrayRef({batch, 1, height, width}),
              "inverse_warp: depth must be (B, 1, H, W) like src, got ", depth.sizes());
  TORCH_CHECK((K.dim() == 2 && K.size(0) == 3 && K.size(1) == 3) ||
                  K.sizes() == at::IntArrayRef({batch, 3, 3}),
              "inverse_warp: K must be (3, 3) or (B, 3, 3), got ", K.sizes());
  TORCH_CHECK(src_T_tgt.sizes() == at::IntArrayRef({batch, 3, 4}) ||
                  src_T_tgt.sizes() == at::IntArrayRef({batch, height, width, 3, 4}),
              "inverse_warp: src_T_tgt must be (B, 3, 4) or (B, H, W, 3, 4), got ", src_T_tgt.sizes());
  TORCH_CHECK(depth.scalar_type() == src.scalar_type() && K.scalar_type() == src.scalar_type() &&
                  src_T_tgt.scalar_type() == src.scalar_type(),
              "inverse_warp: all inputs must share the dtype of src");
  // float32 kernels gather with int32 tap indices (common/bilinear.h).
  TORCH_CHECK(src.scalar_type() != at::kFloat || height * width <= std::numeric_limits<int32_t>::max(),
              "inverse_warp: float32 images must have at most 2^31 - 1 pixels (H * W), got ", height, "x", width,
              "; use float64");
  return {batch, height, width};
}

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
  const bool border = is_border(padding_mode);
  // Shapes first: a bad (e.g. expanded, huge) input must not be copied out before it is refused.
  const WarpShape shape = warp_shape(src_in, depth_in, K_in, src_T_tgt_in);
  const at::Tensor src = src_in.contiguous(), depth = depth_in.contiguous();
  const at::Tensor K = K_in.contiguous(), src_T_tgt = src_T_tgt_in.contiguous();
  at::Tensor warped = at::empty_like(src);
  at::Tensor coords = at::empty({shape.batch, 2, shape.height, shape.width}, src.options());
  at::Tensor z = at::empty({shape.batch, 1, shape.height, shape.width}, src.options());
  at::Tensor valid = at::empty({shape.batch, 1, shape.height, shape.width}, src.options());
  warp_kernels_for_this_cpu().forward(src, depth, camera_table(K, shape.batch), src_T_tgt, border, warped, coords,
                                      z, valid);
  return {warped, coords, z, valid};
}

std::tuple<at::Tensor, at::Tensor, at::Tensor> inverse_warp_backward_cpu(
    const at::Tensor& grad_warped_in, const at::Tensor& grad_coords_in, const at::Tensor& grad_z_in,
    const at::Tensor& src_in, const at::Tensor& depth_in, const at::Tensor& K_in,
    const at::Tensor& src_T_tgt_in, c10::string_view padding_mode, std::array<bool, 3> output_mask) {
  const bool border = is_border(padding_mode);
  const WarpShape shape = warp_shape(src_in, depth_in, K_in, src_T_tgt_in);
  const at::Tensor src = src_in.contiguous(), depth = depth_in.contiguous();
  const at::Tensor K = K_in.contiguous(), src_T_tgt = src_T_tgt_in.contiguous();
  const at::Tensor grad_warped = grad_warped_in.contiguous(), grad_coords = grad_coords_in.contiguous();
  const at::Tensor grad_z = grad_z_in.contiguous();
  // An empty gradient stands for zeros (an output that the loss does not use).
  TORCH_CHECK((grad_warped.numel() == 0 || grad_warped.sizes() == src.sizes()) &&
                  (grad_coords.numel() == 0 ||
                   grad_coords.sizes() == at::IntArrayRef({shape.batch, 2, shape.height, shape.width})) &&
                  (grad_z.numel() == 0 || grad_z.sizes() == depth.sizes()),
              "inverse_warp_backward: gradients must be empty or have the shapes of warped, coords and z");
  const auto [need_src, need_depth, need_pose] = output_mask;
  at::Tensor grad_src = need_src ? at::empty_like(src) : at::empty({0}, src.options());
  at::Tensor grad_depth = need_depth ? at::empty_like(depth) : at::empty({0}, src.options());
  at::Tensor grad_pose = need_pose ? at::empty_like(src_T_tgt) : at::empty({0}, src.options());
  if (need_src || need_depth || need_pose) {
    // Undefined tensors tell the kernel which gradients to skip.
    warp_kernels_for_this_cpu().backward(grad_warped, grad_coords, grad_z, src, depth, camera_table(K, shape.batch),
                                         src_T_tgt, border, need_src ? grad_src : at::Tensor(),
                                         need_depth ? grad_depth : at::Tensor(),
                                         need_pose ? grad_pose : at::Tensor());
  }
  return {grad_src, grad_depth, grad_pose};
}

}  // namespace

TORCH_LIBRARY_IMPL(asanet, CPU, m) {
  m.impl("inverse_warp", &inverse_warp_cpu);
  m.impl("inverse_warp_backward", &inverse_warp_backward_cpu);
}

}  // namespace asanet
