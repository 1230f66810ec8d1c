// asanet::inverse_warp, asanet::inverse_warp_geometric and their backward ops on the CPU
// (docs/operators.md#inverse_warp, paper eq. 1-2 and 5): input checks (common/checks.h), output
// allocation, and the choice of the generic, AVX2 or AVX-512 build of the kernels
// (cpu/vectorized/inverse_warp_kernels.cpp, where the method and its determinism are described).
#include <ATen/ATen.h>
#include <torch/library.h>

#include <algorithm>
#include <string>
#include <vector>

#include "common/checks.h"
#include "cpu/kernel_tables.h"

namespace asanet::cpu {
namespace {

// K and K^-1 per batch element as (B, 18) float64: K^-1 in double precision as the adjugate over
// the determinant (check_warp_inputs has refused a singular K), a few dozen flops in place of a
// batched LU factorisation and its dispatch (about 100 us a call at the demo size).
at::Tensor camera_table(const at::Tensor& K, int64_t batch) {
  const std::vector<double> entries = intrinsics_entries(K);  // one matrix for all, or one per element
  const int64_t matrix_step = entries.size() == 9 ? 0 : 9;
  at::Tensor table = at::empty({batch, 18}, K.options().dtype(at::kDouble));
  const double* m = entries.data();
  double* out = table.mutable_data_ptr<double>();
  for (int64_t b = 0; b < batch; ++b, m += matrix_step, out += 18) {
    const double cofactors[9] = {m[4] * m[8] - m[5] * m[7], m[5] * m[6] - m[3] * m[8], m[3] * m[7] - m[4] * m[6],
                                 m[2] * m[7] - m[1] * m[8], m[0] * m[8] - m[2] * m[6], m[1] * m[6] - m[0] * m[7],
                                 m[1] * m[5] - m[2] * m[4], m[2] * m[3] - m[0] * m[5], m[0] * m[4] - m[1] * m[3]};
    const double determinant = m[0] * cofactors[0] + m[1] * cofactors[1] + m[2] * cofactors[2];
    for (int i = 0; i < 9; ++i) out[i] = m[i];
    // K^-1[i][j] = cofactor[j][i] / det.
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) out[9 + 3 * i + j] = cofactors[3 * j + i] / determinant;
    }
  }
  return table;
}

//! Each part of src with contiguous memory (a copy only where it is not).
std::vector<at::Tensor> contiguous_parts(at::TensorList parts) {
  std::vector<at::Tensor> contiguous;
  contiguous.reserve(parts.size());
  for (const at::Tensor& part : parts) contiguous.push_back(part.contiguous());
  return contiguous;
}

//! A (B, C, H, W) gradient as the backward kernel reads it: in place where its rows are
//! contiguous (any batch, channel and row strides: a channel slice, a gradient expanded over
//! rows); one value broadcast over everything (the gradient of a sum or a mean) as one row of
//! that value with zero strides; else a contiguous copy. Empty stays empty (zeros).
at::Tensor with_readable_rows(const at::Tensor& grad) {
  if (grad.numel() == 0 || grad.stride(3) == 1) return grad;
  const auto strides = grad.strides();
  if (std::all_of(strides.begin(), strides.end(), [](int64_t stride) { return stride == 0; })) {
    const at::Tensor row = grad.as_strided({1}, {1}).expand({grad.size(3)}).contiguous();
    return row.as_strided(grad.sizes(), {0, 0, 0, 1});
  }
  return grad.contiguous();
}

std::vector<at::Tensor> with_readable_rows(at::TensorList grads) {
  std::vector<at::Tensor> readable;
  readable.reserve(grads.size());
  for (const at::Tensor& grad : grads) readable.push_back(with_readable_rows(grad));
  return readable;
}

//! The inputs of a forward, checked and made contiguous where the kernels need it.
struct WarpInputs {
  bool border;
  int64_t batch, height, width;
  std::vector<at::Tensor> src;
  at::Tensor depth, src_T_tgt, camera;
  std::vector<at::Tensor> warped;  // one empty tensor per part, for the samples

  WarpInputs(const char* op, at::TensorList src_in, const at::Tensor& depth_in, const at::Tensor& K,
             const at::Tensor& src_T_tgt_in, c10::string_view padding_mode)
      // Checks first: a bad (e.g. expanded, huge) input must not be copied out before it is refused.
      : border(check_warp_inputs(op, src_in, depth_in, K, src_T_tgt_in, padding_mode)),
        batch(src_in[0].size(0)), height(src_in[0].size(2)), width(src_in[0].size(3)),
        src(contiguous_parts(src_in)), depth(depth_in.contiguous()), src_T_tgt(src_T_tgt_in.contiguous()),
        camera(camera_table(K, batch)) {  // K read in place, any strides
    for (const at::Tensor& part : src) warped.push_back(at::empty_like(part));
  }
  at::Tensor plane(int64_t channels) const { return at::empty({batch, channels, height, width}, src[0].options()); }
};

//! inverse_warp_geometric's last part of src: the source depth, one channel.
void check_source_depth_part(const char* op, at::TensorList src) {
  if (src.empty() || !src.back().defined() || src.back().dim() != 4) return;  // check_warp_inputs' message
  const std::string name = warp_part_name(src.size(), src.size() - 1);
  TORCH_CHECK_VALUE(src.back().size(1) == 1, op, ": the last part of src, ", name,
                    ", must be the source depth (B, 1, H, W), got ", src.back().sizes());
}

std::tuple<std::vector<at::Tensor>, at::Tensor, at::Tensor, at::Tensor> inverse_warp_cpu(
    at::TensorList src, const at::Tensor& depth, const at::Tensor& K, const at::Tensor& src_T_tgt,
    c10::string_view padding_mode) {
  const WarpInputs in("asanet.inverse_warp", src, depth, K, src_T_tgt, padding_mode);
  at::Tensor coords = in.plane(2), z = in.plane(1), valid = in.plane(1);
  warp_kernels_for_this_cpu().forward(in.src, in.depth, in.camera, in.src_T_tgt, in.border, in.warped, coords, z,
                                      valid, at::Tensor());
  return {in.warped, coords, z, valid};
}

std::tuple<std::vector<at::Tensor>, at::Tensor> inverse_warp_geometric_cpu(
    at::TensorList src, const at::Tensor& depth, const at::Tensor& K, const at::Tensor& src_T_tgt,
    c10::string_view padding_mode) {
  constexpr const char* op = "asanet.inverse_warp_geometric";
  check_source_depth_part(op, src);
  const WarpInputs in(op, src, depth, K, src_T_tgt, padding_mode);
  at::Tensor geometric_error = in.plane(1);
  warp_kernels_for_this_cpu().forward(in.src, in.depth, in.camera, in.src_T_tgt, in.border, in.warped, at::Tensor(),
                                      at::Tensor(), at::Tensor(), geometric_error);
  return {in.warped, geometric_error};
}

//! The output gradients a backward op receives (each empty for zeros) and, with
//! grad_geometric_error, the forward's sampled depth.
struct OutputGradients {
  at::TensorList warped;
  const at::Tensor& coords;
  const at::Tensor& z;
  const at::Tensor& geometric_error;
  const at::Tensor& sampled_depth;
};

//! Checks an output gradient of shape (B, channels, H, W) where it is given.
void check_plane_gradient(const char* op, const char* name, const at::Tensor& grad, at::TensorList src,
                          int64_t channels, const char* meaning) {
  if (grad.numel() == 0) return;
  check_gradient(op, name, grad, {src[0].size(0), channels, src[0].size(2), src[0].size(3)}, "src", src[0], meaning);
}

void check_output_gradients(const char* op, const OutputGradients& grads, at::TensorList src,
                            const c10::List<bool>& output_mask) {
  const size_t parts = src.size();
  TORCH_CHECK_VALUE(grads.warped.size() == parts, op, ": grad_warped must hold one gradient per part of src (",
                    parts, "), got ", grads.warped.size());
  TORCH_CHECK_VALUE(output_mask.size() == parts + 2, op,
                    ": output_mask must hold one entry per part of src, then depth and src_T_tgt (", parts + 2,
                    "), got ", output_mask.size());
  // An empty gradient stands for zeros (an output that the loss does not use).
  for (size_t i = 0; i < parts; ++i) {
    if (grads.warped[i].numel() > 0) {
      const std::string name = parts == 1 ? std::string("grad_warped") : "grad_warped[" + std::to_string(i) + "]";
      const std::string part = warp_part_name(parts, i);
      check_gradient(op, name.c_str(), grads.warped[i], src[i].sizes(), part.c_str(), src[i], "(the shape of warped)");
    }
  }
  check_plane_gradient(op, "grad_coords", grads.coords, src, 2, "(the shape of coords, (B, 2, H, W))");
  check_plane_gradient(op, "grad_z", grads.z, src, 1, "(the shape of z, (B, 1, H, W))");
  check_plane_gradient(op, "grad_geometric_error", grads.geometric_error, src, 1,
                       "(the shape of geometric_error, (B, 1, H, W))");
  if (grads.geometric_error.numel() > 0) {
    check_gradient(op, "sampled_depth", grads.sampled_depth, {src[0].size(0), 1, src[0].size(2), src[0].size(3)},
                   "src", src[0], "(the last part of warped, (B, 1, H, W))");
  }
}

std::tuple<std::vector<at::Tensor>, at::Tensor, at::Tensor> warp_backward_cpu(
    const char* op, const OutputGradients& grads, at::TensorList src_in, const at::Tensor& depth_in,
    const at::Tensor& K, const at::Tensor& src_T_tgt_in, c10::string_view padding_mode,
    const c10::List<bool>& output_mask) {
  const bool border = check_warp_inputs(op, src_in, depth_in, K, src_T_tgt_in, padding_mode);
  check_output_gradients(op, grads, src_in, output_mask);
  const size_t parts = src_in.size();
  const std::vector<at::Tensor> src = contiguous_parts(src_in), grad_warped = with_readable_rows(grads.warped);
  const at::Tensor depth = depth_in.contiguous();
  const at::Tensor src_T_tgt = src_T_tgt_in.contiguous();
  const at::TensorOptions options = src[0].options();
  const bool need_depth = output_mask.get(parts), need_pose = output_mask.get(parts + 1);
  // Gradients not asked for come back empty; undefined tensors tell the kernel which to skip.
  std::vector<at::Tensor> grad_src, grad_src_kernel;
  bool need_any = need_depth || need_pose;
  for (size_t i = 0; i < parts; ++i) {
    const bool need_part = output_mask.get(i);
    grad_src.push_back(need_part ? at::empty_like(src[i]) : at::empty({0}, options));
    grad_src_kernel.push_back(need_part ? grad_src.back() : at::Tensor());
    need_any = need_any || need_part;
  }
  at::Tensor grad_depth = need_depth ? at::empty_like(depth) : at::empty({0}, options);
  at::Tensor grad_pose = need_pose ? at::empty_like(src_T_tgt) : at::empty({0}, options);
  if (need_any) {
    const bool with_error = grads.geometric_error.numel() > 0;
    warp_kernels_for_this_cpu().backward(
        grad_warped, with_readable_rows(grads.coords), with_readable_rows(grads.z),
        with_error ? with_readable_rows(grads.geometric_error) : at::Tensor(),
        with_error ? with_readable_rows(grads.sampled_depth) : at::Tensor(), src, depth,
        camera_table(K, src[0].size(0)), src_T_tgt, border, grad_src_kernel,
        need_depth ? grad_depth : at::Tensor(), need_pose ? grad_pose : at::Tensor());
  }
  return {grad_src, grad_depth, grad_pose};
}

std::tuple<std::vector<at::Tensor>, at::Tensor, at::Tensor> inverse_warp_backward_cpu(
    at::TensorList grad_warped, const at::Tensor& grad_coords, const at::Tensor& grad_z, at::TensorList src,
    const at::Tensor& depth, const at::Tensor& K, const at::Tensor& src_T_tgt, c10::string_view padding_mode,
    const c10::List<bool>& output_mask) {
  const at::Tensor none;
  return warp_backward_cpu("asanet._inverse_warp_backward", {grad_warped, grad_coords, grad_z, none, none}, src,
                           depth, K, src_T_tgt, padding_mode, output_mask);
}

std::tuple<std::vector<at::Tensor>, at::Tensor, at::Tensor> inverse_warp_geometric_backward_cpu(
    at::TensorList grad_warped, const at::Tensor& grad_geometric_error, const at::Tensor& sampled_depth,
    at::TensorList src, const at::Tensor& depth, const at::Tensor& K, const at::Tensor& src_T_tgt,
    c10::string_view padding_mode, const c10::List<bool>& output_mask) {
  constexpr const char* op = "asanet._inverse_warp_geometric_backward";
  check_source_depth_part(op, src);
  const at::Tensor none;
  return warp_backward_cpu(op, {grad_warped, none, none, grad_geometric_error, sampled_depth}, src, depth, K,
                           src_T_tgt, padding_mode, output_mask);
}

}  // namespace
}  // namespace asanet::cpu

TORCH_LIBRARY_IMPL(asanet, CPU, m) {
  m.impl("inverse_warp", &asanet::cpu::inverse_warp_cpu);
  m.impl("_inverse_warp_backward", &asanet::cpu::inverse_warp_backward_cpu);
  m.impl("inverse_warp_geometric", &asanet::cpu::inverse_warp_geometric_cpu);
  m.impl("_inverse_warp_geometric_backward", &asanet::cpu::inverse_warp_geometric_backward_cpu);
}
