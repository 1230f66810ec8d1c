// Checks at the top of the op entry points (csrc/ops/cpu/*.cpp) for direct torch.ops.asanet
// calls: the Python wrappers run the user-facing checks first, these only keep the kernels from
// receiving tensors they cannot handle. Include only from units built without AVX2 flags.
#pragma once

#include <ATen/ATen.h>

namespace asanet::cpu {

//! `tensor` has the shape, dtype and device of `reference`.
inline void check_same_layout(const char* op, const char* name, const at::Tensor& tensor,
                       const char* reference_name, const at::Tensor& reference) {
  TORCH_CHECK(tensor.sizes() == reference.sizes(), op, ": ", name, " must have the shape of ", reference_name,
              " ", reference.sizes(), ", got ", tensor.sizes());
  TORCH_CHECK(tensor.scalar_type() == reference.scalar_type(), op, ": ", name, " must have the dtype of ",
              reference_name, " (", reference.scalar_type(), "), got ", tensor.scalar_type());
  TORCH_CHECK(tensor.device() == reference.device(), op, ": ", name, " must be on the device of ",
              reference_name, " (", reference.device(), "), got ", tensor.device());
}

//! Two (B, C, H, W) float32/float64 CPU tensors of one shape and dtype, H, W >= 2.
inline void check_image_pair(const char* op, const char* first_name, const at::Tensor& first,
                      const char* second_name, const at::Tensor& second) {
  TORCH_CHECK(first.dim() == 4, op, ": ", first_name, " must have shape (B, C, H, W), got ", first.sizes());
  TORCH_CHECK(first.scalar_type() == at::kFloat || first.scalar_type() == at::kDouble, op, ": ", first_name,
              " must be float32 or float64, got ", first.scalar_type());
  TORCH_CHECK(first.device().is_cpu(), op, ": ", first_name, " must be on the CPU, got ", first.device());
  TORCH_CHECK(first.size(2) >= 2 && first.size(3) >= 2, op, ": ", first_name,
              " must be at least 2x2 pixels, got ", first.sizes());
  check_same_layout(op, second_name, second, first_name, first);
}

//! `tensor` itself when its rows are contiguous ((B, C, H, W) with strides (*, *, W, 1)), else a
//! contiguous copy: kernels that take batch and channel strides then read channel slices
//! (such as warped[:, :3]) without a copy.
inline at::Tensor with_contiguous_rows(const at::Tensor& tensor) {
  const bool rows_contiguous = tensor.stride(3) == 1 && tensor.stride(2) == tensor.size(3);
  return rows_contiguous ? tensor : tensor.contiguous();
}

}  // namespace asanet::cpu
