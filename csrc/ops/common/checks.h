// Input checks of the op entry points (csrc/ops/cpu/*.cpp). The Python wrappers
// (python/asanet/ops/) run the same checks first, in the same order and with the same messages
// (python/asanet/_validation.py), so a direct torch.ops.asanet call fails as the wrapper
// does: a bad shape, size, device or value raises ValueError (TORCH_CHECK_VALUE), a bad dtype
// TypeError (TORCH_CHECK_TYPE), and every message starts with the op ("asanet.ssim: ") and names
// the argument, what was expected and what was given. The kernels trust inputs that passed.
//
// The checks of each op are here too (check_image_pair, check_depth_pair, check_warp_inputs,
// check_auto_select_inputs, check_motion_field_pose_inputs, ...), with with_contiguous_rows, the
// one input preparation that several ops share; the op files only check, allocate and call the
// kernels.
#pragma once

// Inline functions of a unit built with AVX2 flags may be the copy the linker keeps for every
// unit, and would then run AVX2 instructions on CPUs without them.
#ifdef CPU_CAPABILITY
#error "common/checks.h is built without vector flags: include it only from csrc/ops/*.cpp and csrc/ops/cpu/*.cpp"
#endif

#include <ATen/ATen.h>
#include <ATen/Dispatch.h>

#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "cpu/vectorized/auto_select_kernels.h"

namespace asanet::cpu {

//! A dtype as Python prints it: "torch.float32".
inline std::string dtype_name(at::ScalarType dtype) { return "torch." + std::string(c10::getDtypeNames(dtype).first); }

//! Sizes as a Python tuple: "(2, 3)", "(5,)", "()".
inline std::string tuple_string(at::IntArrayRef sizes) {
  std::ostringstream text;
  text << "(";
  for (size_t i = 0; i < sizes.size(); ++i) text << (i > 0 ? ", " : "") << sizes[i];
  text << (sizes.size() == 1 ? ",)" : ")");
  return text.str();
}

//! A number roughly as Python prints a float: "1.5", "2.0", "nan", "-inf".
inline std::string float_string(double value) {
  std::ostringstream text;
  text << value;
  std::string printed = text.str();
  if (std::isfinite(value) && printed.find_first_of(".e") == std::string::npos) printed += ".0";
  return printed;
}

//! The values of a tensor as a Python list: "[0.0, 2.5]".
inline std::string list_string(const at::Tensor& values) {
  const at::Tensor flat = values.to(at::kDouble).contiguous().view(-1);
  std::string text = "[";
  for (int64_t i = 0; i < flat.numel(); ++i) {
    text += (i > 0 ? ", " : "") + float_string(flat.const_data_ptr<double>()[i]);
  }
  return text + "]";
}

//! "shape (2, 3, 4, 5), dtype torch.float32, device cpu", as _validation.describe.
inline std::string describe(const at::Tensor& tensor) {
  std::ostringstream text;
  text << "shape " << tuple_string(tensor.sizes()) << ", dtype " << dtype_name(tensor.scalar_type()) << ", device "
       << tensor.device();
  return text.str();
}

//! A non-empty float32/float64 tensor with one of the ranks `ranks`.
inline void check_float_tensor(const char* op, const char* name, const at::Tensor& tensor,
                               std::initializer_list<int64_t> ranks) {
  TORCH_CHECK_TYPE(tensor.scalar_type() == at::kFloat || tensor.scalar_type() == at::kDouble, op, ": ", name,
                   " must be float32 or float64, got ", dtype_name(tensor.scalar_type()));
  bool rank_allowed = false;
  for (const int64_t rank : ranks) rank_allowed = rank_allowed || tensor.dim() == rank;
  if (!rank_allowed) {
    std::ostringstream allowed;
    for (const int64_t rank : ranks) allowed << (allowed.tellp() > 0 ? " or " : "") << rank;
    TORCH_CHECK_VALUE(false, op, ": ", name, " must have ", allowed.str(), " dimensions, got ", describe(tensor));
  }
  TORCH_CHECK_VALUE(tensor.numel() > 0, op, ": ", name, " must not be empty, got ", describe(tensor));
}

//! "(2, *, 4)": an expected shape, -1 matching any size.
inline std::string shape_pattern(at::IntArrayRef expected) {
  std::ostringstream text;
  text << "(";
  for (size_t i = 0; i < expected.size(); ++i) {
    text << (i > 0 ? ", " : "");
    if (expected[i] < 0) {
      text << "*";
    } else {
      text << expected[i];
    }
  }
  text << ")";
  return text.str();
}

inline bool has_shape(const at::Tensor& tensor, at::IntArrayRef expected) {
  if (tensor.dim() != static_cast<int64_t>(expected.size())) return false;
  for (size_t i = 0; i < expected.size(); ++i) {
    if (expected[i] >= 0 && tensor.size(i) != expected[i]) return false;
  }
  return true;
}

//! `tensor`'s shape against `expected` (-1 matches any size); `meaning` (pieces of text) says
//! what the shape is, e.g. "(B, 1, H, W) like src".
template <typename... Meaning>
void check_shape(const char* op, const char* name, const at::Tensor& tensor, at::IntArrayRef expected,
                 const Meaning&... meaning) {
  TORCH_CHECK_VALUE(has_shape(tensor, expected), op, ": ", name, " must have shape ", shape_pattern(expected), " ",
                    meaning..., ", got ", describe(tensor));
}

//! A tensor and its argument name; a null tensor stands for an input not given.
struct NamedTensor {
  const char* name;
  const at::Tensor* tensor;
};

//! The given tensors share the first one's device (ValueError) and dtype (TypeError), and that
//! device is the CPU (the kernels are CPU kernels).
inline void check_same_device_and_dtype(const char* op, const std::vector<NamedTensor>& named) {
  const NamedTensor* first = nullptr;
  for (const NamedTensor& entry : named) {
    if (entry.tensor == nullptr) continue;
    if (first == nullptr) {
      first = &entry;
      continue;
    }
    const at::Tensor& tensor = *entry.tensor;
    const at::Tensor& reference = *first->tensor;
    TORCH_CHECK_VALUE(tensor.device() == reference.device(), op, ": ", entry.name, " is on ", tensor.device(), " but ",
                      first->name, " is on ", reference.device(), "; all inputs must be on the same device");
    TORCH_CHECK_TYPE(tensor.scalar_type() == reference.scalar_type(), op, ": ", entry.name, " has dtype ",
                     dtype_name(tensor.scalar_type()), " but ", first->name, " has ",
                     dtype_name(reference.scalar_type()), "; all inputs must have the same dtype");
  }
  TORCH_CHECK_VALUE(first == nullptr || first->tensor->device().is_cpu(), op, ": ", first->name,
                    " must be on the CPU (this is the CPU kernel), got device ", first->tensor->device());
}

inline void check_same_device_and_dtype(const char* op, std::initializer_list<NamedTensor> named) {
  check_same_device_and_dtype(op, std::vector<NamedTensor>(named));
}

//! Bilinear sampling with align_corners=True and reflection padding need H, W >= 2.
inline void check_min_image_size(const char* op, const char* name, const at::Tensor& tensor) {
  TORCH_CHECK_VALUE(tensor.size(-2) >= 2 && tensor.size(-1) >= 2, op, ": ", name,
                    " must be at least 2x2 pixels (H, W >= 2), got ", describe(tensor));
}

//! The gradient `grad` of a backward op: the shape `expected`, and the dtype and device of
//! `input`.
template <typename... Meaning>
void check_gradient(const char* op, const char* name, const at::Tensor& grad, at::IntArrayRef expected,
                    const char* input_name, const at::Tensor& input, const Meaning&... meaning) {
  check_shape(op, name, grad, expected, meaning...);
  check_same_device_and_dtype(op, {{input_name, &input}, {name, &grad}});
}

//! `tensor` itself when its rows are contiguous ((B, C, H, W) with strides (*, *, W, 1)), else a
//! contiguous copy: kernels that take batch and channel strides then read channel slices
//! (such as warped[:, :3]) without a copy.
inline at::Tensor with_contiguous_rows(const at::Tensor& tensor) {
  const bool rows_contiguous = tensor.stride(3) == 1 && tensor.stride(2) == tensor.size(3);
  return rows_contiguous ? tensor : tensor.contiguous();
}

// ---------------------------------------------------------------------------------------------
// The checks of each op, in the order of its Python wrapper.
// ---------------------------------------------------------------------------------------------

//! ssim, photometric_error: two (B, C, H, W) images of one shape, dtype and device, at least 2x2
//! (python/asanet/ops/ssim.py, check_image_pair).
inline void check_image_pair(const char* op, const char* first_name, const at::Tensor& first, const char* second_name,
                             const at::Tensor& second) {
  check_float_tensor(op, first_name, first, {4});
  check_min_image_size(op, first_name, first);
  check_float_tensor(op, second_name, second, {4});
  check_shape(op, second_name, second, first.sizes(), "(the shape of ", first_name, ")");
  check_same_device_and_dtype(op, {{first_name, &first}, {second_name, &second}});
}

//! photometric_error: the weight of the SSIM term.
inline void check_alpha(const char* op, double alpha) {
  TORCH_CHECK_VALUE(alpha >= 0.0 && alpha <= 1.0, op, ": alpha must be a finite number in [0, 1], got ", float_string(alpha));
}

//! geometric_error: z and interpolated_depth (B, 1, H, W) of one shape, dtype and device.
inline void check_depth_pair(const char* op, const at::Tensor& z, const at::Tensor& interpolated_depth) {
  check_float_tensor(op, "z", z, {4});
  check_shape(op, "z", z, {-1, 1, -1, -1}, "((B, 1, H, W))");
  check_float_tensor(op, "interpolated_depth", interpolated_depth, {4});
  check_shape(op, "interpolated_depth", interpolated_depth, z.sizes(), "(the shape of z)");
  check_same_device_and_dtype(op, {{"z", &z}, {"interpolated_depth", &interpolated_depth}});
}

//! motion_field_pose: residual (B, 6, H, W) and src_T_tgt (B, 3, 4) or (B, 4, 4) of one dtype on
//! the CPU.
inline void check_motion_field_pose_inputs(const char* op, const at::Tensor& residual, const at::Tensor& src_T_tgt) {
  check_float_tensor(op, "residual", residual, {4});
  check_shape(op, "residual", residual, {-1, 6, -1, -1}, "((B, 6, H, W) rotation vectors, then translations)");
  check_float_tensor(op, "src_T_tgt", src_T_tgt, {3});
  check_shape(op, "src_T_tgt", src_T_tgt, {residual.size(0), src_T_tgt.size(1) == 4 ? 4 : 3, 4},
              "((B, 3, 4) or (B, 4, 4) of residual's batch)");
  check_same_device_and_dtype(op, {{"residual", &residual}, {"src_T_tgt", &src_T_tgt}});
}

//! inverse_warp: the entries of a float32 / float64 K ((3, 3) or (B, 3, 3), any strides) as
//! double, row-major, 9 per matrix (one matrix for a (3, 3) K): read in place, without the
//! conversion and copy ops of at::Tensor::to (a few microseconds each, at every call).
inline std::vector<double> intrinsics_entries(const at::Tensor& K) {
  const bool batched = K.dim() == 3;
  const int64_t count = batched ? K.size(0) : 1;
  const int64_t batch_stride = batched ? K.stride(0) : 0, row_stride = K.stride(-2), column_stride = K.stride(-1);
  std::vector<double> entries(9 * count);
  AT_DISPATCH_FLOATING_TYPES(K.scalar_type(), "asanet::intrinsics_entries", [&] {
    const scalar_t* data = K.const_data_ptr<scalar_t>();
    for (int64_t b = 0; b < count; ++b) {
      for (int64_t i = 0; i < 3; ++i) {
        for (int64_t j = 0; j < 3; ++j) {
          entries[9 * b + 3 * i + j] = static_cast<double>(data[b * batch_stride + i * row_stride + j * column_stride]);
        }
      }
    }
  });
  return entries;
}

//! inverse_warp: every K of the batch finite and invertible, as the wrapper checks it: |det K| >
//! 1e-12, absolutely and relative to Hadamard's bound (the product of K's row lengths), so that a
//! singular K with large entries, whose determinant's round-off exceeds 1e-12, is refused too (here
//! by the 3x3 cofactor formula, cheaper than at::linalg_det for a few matrices).
inline void check_invertible_intrinsics(const char* op, const at::Tensor& K, int64_t batch) {
  const std::vector<double> entries = intrinsics_entries(K);
  const double* m = entries.data();
  const int64_t count = static_cast<int64_t>(entries.size()) / 9;
  for (int64_t i = 0; i < 9 * count; ++i) {
    TORCH_CHECK_VALUE(std::isfinite(m[i]), op, ": K must hold finite values (no NaN or infinity)");
  }
  std::vector<double> determinants(count);
  bool invertible = true;
  for (int64_t i = 0; i < count; ++i, m += 9) {
    determinants[i] =
        m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6]) + m[2] * (m[3] * m[7] - m[4] * m[6]);
    const double hadamard = std::sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2]) *
                            std::sqrt(m[3] * m[3] + m[4] * m[4] + m[5] * m[5]) *
                            std::sqrt(m[6] * m[6] + m[7] * m[7] + m[8] * m[8]);
    const double magnitude = std::abs(determinants[i]);
    invertible = invertible && magnitude > 1e-12 && magnitude > 1e-12 * hadamard;
  }
  if (!invertible) {
    // A (3, 3) K stands for all B matrices: list its determinant B times, as the wrapper does.
    const at::Tensor listed = at::tensor(determinants, at::kDouble).expand({batch});
    TORCH_CHECK_VALUE(false, op, ": K must be invertible, got determinant(s) ", list_string(listed));
  }
}

//! inverse_warp: the name of part `index` of src in messages, as the wrapper names it: "src" when
//! src is one tensor (one part), else "src[0]", "src[1]", ...
inline std::string warp_part_name(size_t parts, size_t index) {
  return parts == 1 ? std::string("src") : "src[" + std::to_string(index) + "]";
}

//! inverse_warp: src one or more parts (B, C_i, H, W) of one B, H, W, depth (B, 1, H, W), K (3, 3)
//! or (B, 3, 3) invertible, src_T_tgt (B, 3, 4) or (B, H, W, 3, 4) (the wrapper also takes 4x4
//! poses and passes their first three rows), of one dtype on the CPU; float32 images of at most
//! 2^31 - 1 pixels with a 5-pixel margin, (H + 5) * (W + 5) (the float32 kernels index taps with
//! int32 in a padded plane, common/bilinear.h).
//! Returns whether padding_mode is "border" (else "zeros").
inline bool check_warp_inputs(const char* op, at::TensorList src, const at::Tensor& depth, const at::Tensor& K,
                              const at::Tensor& src_T_tgt, c10::string_view padding_mode) {
  TORCH_CHECK_VALUE(!src.empty(), op,
                    ": src must be a tensor or a non-empty sequence of tensors, got an empty sequence");
  std::vector<std::string> names(src.size());
  for (size_t i = 0; i < src.size(); ++i) names[i] = warp_part_name(src.size(), i);
  check_float_tensor(op, names[0].c_str(), src[0], {4});
  const int64_t batch = src[0].size(0), height = src[0].size(2), width = src[0].size(3);
  check_min_image_size(op, names[0].c_str(), src[0]);
  for (size_t i = 1; i < src.size(); ++i) {
    check_float_tensor(op, names[i].c_str(), src[i], {4});
    check_shape(op, names[i].c_str(), src[i], {batch, -1, height, width}, "(B, *, H, W) like src[0]");
  }
  check_float_tensor(op, "depth", depth, {4});
  check_shape(op, "depth", depth, {batch, 1, height, width}, "(B, 1, H, W) like src");
  check_float_tensor(op, "K", K, {2, 3});
  if (K.dim() == 2) {
    check_shape(op, "K", K, {3, 3}, "((3, 3) or (B, 3, 3))");
  } else {
    check_shape(op, "K", K, {batch, 3, 3}, "((3, 3) or (B, 3, 3))");
  }
  check_float_tensor(op, "src_T_tgt", src_T_tgt, {3, 5});
  if (src_T_tgt.dim() == 3) {
    check_shape(op, "src_T_tgt", src_T_tgt, {batch, 3, 4}, "(global (B, 3, 4))");
  } else {
    check_shape(op, "src_T_tgt", src_T_tgt, {batch, height, width, 3, 4}, "(per-pixel (B, H, W, 3, 4))");
  }
  std::vector<NamedTensor> named;
  for (size_t i = 0; i < src.size(); ++i) named.push_back({names[i].c_str(), &src[i]});
  named.insert(named.end(), {{"depth", &depth}, {"K", &K}, {"src_T_tgt", &src_T_tgt}});
  check_same_device_and_dtype(op, named);
  TORCH_CHECK_VALUE(padding_mode == "border" || padding_mode == "zeros", op,
                    ": padding_mode must be one of ('border', 'zeros'), got '", std::string(padding_mode), "'");
  check_invertible_intrinsics(op, K, batch);
  // The taps index a plane padded by 2 pixels before and 3 after each row and column
  // (common/bilinear.h, RowTaps::padded_index).
  TORCH_CHECK_VALUE(src[0].scalar_type() != at::kFloat ||
                        (height + 5) * (width + 5) <= std::numeric_limits<int32_t>::max(),
                    op, ": src must have at most ", std::numeric_limits<int32_t>::max(),
                    " pixels with a 5-pixel margin ((H + 5) * (W + 5)) in float32 (the CPU kernels index taps with "
                    "int32), got ", height, "x", width, "; use float64");
  return padding_mode == "border";
}

//! auto_select: error inputs (B, S, H, W) of one dtype on the CPU, S in [1, 2^14] (the int32
//! route holds each source in 14 bits), ge_dynamic given exactly when pe_dynamic and ge_rigid
//! are (M_dyn takes both ge terms or neither), eta positive and finite.
inline void check_auto_select_inputs(const char* op, const at::Tensor& pe_rigid, const at::Tensor* pe_identity,
                                     const at::Tensor* pe_dynamic, const at::Tensor* ge_rigid,
                                     const at::Tensor* ge_dynamic, double eta) {
  const std::initializer_list<NamedTensor> named = {{"pe_rigid", &pe_rigid},
                                                    {"pe_identity", pe_identity},
                                                    {"pe_dynamic", pe_dynamic},
                                                    {"ge_rigid", ge_rigid},
                                                    {"ge_dynamic", ge_dynamic}};
  check_float_tensor(op, "pe_rigid", pe_rigid, {4});
  for (const NamedTensor& other : named) {
    if (other.tensor == nullptr || other.tensor == &pe_rigid) continue;
    check_float_tensor(op, other.name, *other.tensor, {4});
    check_shape(op, other.name, *other.tensor, pe_rigid.sizes(), "(B, S, H, W) like pe_rigid");
  }
  check_same_device_and_dtype(op, named);
  TORCH_CHECK_VALUE(ge_dynamic == nullptr || (ge_rigid != nullptr && pe_dynamic != nullptr), op,
                    ": ge_dynamic needs ge_rigid and pe_dynamic: the dynamic test compares rigid and dynamic errors");
  TORCH_CHECK_VALUE(ge_dynamic != nullptr || ge_rigid == nullptr || pe_dynamic == nullptr, op,
                    ": ge_dynamic must be given when pe_dynamic and ge_rigid are: ge_sel would be undefined");
  TORCH_CHECK_VALUE(std::isfinite(eta) && eta > 0, op, ": eta must be a positive finite number, got ",
                    float_string(eta));
  TORCH_CHECK_VALUE(pe_rigid.size(1) <= kMaxAutoSelectSources, op, ": pe_rigid must have at most ",
                    kMaxAutoSelectSources, " sources (dimension 1), got ", describe(pe_rigid));
}

//! auto_select_backward: grad_pe and route (B, 1, H, W), route int32, grad_ge empty (no ge
//! inputs) or like grad_pe, sources in [1, 2^14].
inline void check_auto_select_gradients(const char* op, const at::Tensor& grad_pe, const at::Tensor& grad_ge,
                                        const at::Tensor& route, int64_t sources) {
  check_shape(op, "route", route, {-1, 1, -1, -1}, "((B, 1, H, W))");
  TORCH_CHECK_TYPE(route.scalar_type() == at::kInt, op, ": route must be int32, got ", dtype_name(route.scalar_type()));
  check_float_tensor(op, "grad_pe", grad_pe, {4});
  check_shape(op, "grad_pe", grad_pe, route.sizes(), "(the shape of route)");
  if (grad_ge.numel() > 0) {
    check_shape(op, "grad_ge", grad_ge, route.sizes(), "(the shape of route, or empty without ge inputs)");
  }
  check_same_device_and_dtype(op, {{"grad_pe", &grad_pe}, {"grad_ge", grad_ge.numel() > 0 ? &grad_ge : nullptr}});
  TORCH_CHECK_VALUE(sources >= 1 && sources <= kMaxAutoSelectSources, op, ": sources must be in [1, ",
                    kMaxAutoSelectSources, "], got ", sources);
}

}  // namespace asanet::cpu
