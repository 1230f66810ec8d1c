// CPU kernels of asanet::auto_select and asanet::auto_select_backward (SPEC §3.4, paper eq. 10-13).
//
// One pass over the pixels: per source s the dynamic test, the selected errors, their running
// minima over s (ties keep the lowest s; a NaN wins over numbers, as torch.min), and the
// identity minimum for the auto-mask. Every output element is written by one thread.
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>
#include <torch/library.h>

#include <array>
#include <cmath>

namespace asanet {
namespace {

constexpr int64_t kGrain = 4096;

// Walks the flat (batch, pixel) index without a division per pixel.
struct PixelCursor {
  int64_t flat, batch, pixel;
  const int64_t plane;
  PixelCursor(int64_t start, int64_t plane_size)
      : flat(start), batch(start / plane_size), pixel(start % plane_size), plane(plane_size) {}
  void advance() {
    ++flat;
    if (++pixel == plane) {
      pixel = 0;
      ++batch;
    }
  }
};

// torch.min's order: a NaN is smaller than every number; the first of equals wins.
template <typename scalar_t>
inline bool replaces_minimum(scalar_t candidate, scalar_t current) {
  return candidate < current || (std::isnan(candidate) && !std::isnan(current));
}

const at::Tensor* optional_ptr(const c10::optional<at::Tensor>& tensor) {
  return tensor.has_value() && tensor->defined() ? &*tensor : nullptr;
}

template <typename scalar_t>
const scalar_t* data_or_null(const at::Tensor& tensor) {
  return tensor.defined() ? tensor.data_ptr<scalar_t>() : nullptr;
}

at::Tensor contiguous_or_undefined(const c10::optional<at::Tensor>& tensor) {
  const at::Tensor* ptr = optional_ptr(tensor);
  return ptr ? ptr->contiguous() : at::Tensor();
}

std::tuple<at::Tensor, at::Tensor, at::Tensor, at::Tensor, at::Tensor, at::Tensor> auto_select_cpu(
    const at::Tensor& pe_rigid_in, const c10::optional<at::Tensor>& pe_identity_in,
    const c10::optional<at::Tensor>& pe_dynamic_in, const c10::optional<at::Tensor>& ge_rigid_in,
    const c10::optional<at::Tensor>& ge_dynamic_in, double eta) {
  TORCH_CHECK(pe_rigid_in.dim() == 4, "auto_select: pe_rigid must be (B, S, H, W), got ", pe_rigid_in.sizes());
  for (const auto* other : {&pe_identity_in, &pe_dynamic_in, &ge_rigid_in, &ge_dynamic_in}) {
    const at::Tensor* tensor = optional_ptr(*other);
    TORCH_CHECK(tensor == nullptr || (tensor->sizes() == pe_rigid_in.sizes() &&
                                      tensor->scalar_type() == pe_rigid_in.scalar_type()),
                "auto_select: every error input must have the shape and dtype of pe_rigid");
  }
  TORCH_CHECK(!optional_ptr(ge_dynamic_in) || (optional_ptr(ge_rigid_in) && optional_ptr(pe_dynamic_in)),
              "auto_select: ge_dynamic needs ge_rigid and pe_dynamic");
  const at::Tensor pe_rigid = pe_rigid_in.contiguous();
  const at::Tensor pe_identity = contiguous_or_undefined(pe_identity_in);
  const at::Tensor pe_dynamic = contiguous_or_undefined(pe_dynamic_in);
  const at::Tensor ge_rigid = contiguous_or_undefined(ge_rigid_in);
  const at::Tensor ge_dynamic = contiguous_or_undefined(ge_dynamic_in);
  const int64_t batch = pe_rigid.size(0), sources = pe_rigid.size(1);
  const int64_t plane = pe_rigid.size(2) * pe_rigid.size(3);
  const bool has_ge = ge_rigid.defined();
  const auto options = pe_rigid.options();
  const std::vector<int64_t> single_shape = {batch, 1, pe_rigid.size(2), pe_rigid.size(3)};

  at::Tensor pe = at::empty(single_shape, options);
  at::Tensor auto_mask = at::empty(single_shape, options);
  at::Tensor dynamic_mask = at::empty_like(pe_rigid);
  at::Tensor pe_index = at::empty(single_shape, options.dtype(at::kLong));
  at::Tensor ge = has_ge ? at::empty(single_shape, options) : at::empty({0}, options);
  at::Tensor ge_index = has_ge ? at::empty(single_shape, options.dtype(at::kLong)) : at::empty({0}, options.dtype(at::kLong));

  AT_DISPATCH_FLOATING_TYPES(pe_rigid.scalar_type(), "asanet::auto_select", [&] {
    const scalar_t* pe_r = pe_rigid.data_ptr<scalar_t>();
    const scalar_t* pe_id = data_or_null<scalar_t>(pe_identity);
    const scalar_t* pe_d = data_or_null<scalar_t>(pe_dynamic);
    const scalar_t* ge_r = data_or_null<scalar_t>(ge_rigid);
    const scalar_t* ge_d = data_or_null<scalar_t>(ge_dynamic);
    scalar_t* pe_out = pe.data_ptr<scalar_t>();
    scalar_t* auto_out = auto_mask.data_ptr<scalar_t>();
    scalar_t* dynamic_out = dynamic_mask.data_ptr<scalar_t>();
    int64_t* pe_index_out = pe_index.data_ptr<int64_t>();
    scalar_t* ge_out = has_ge ? ge.data_ptr<scalar_t>() : nullptr;
    int64_t* ge_index_out = has_ge ? ge_index.data_ptr<int64_t>() : nullptr;
    const scalar_t margin = static_cast<scalar_t>(eta);

    at::parallel_for(0, batch * plane, kGrain, [&](int64_t begin, int64_t end) {
      for (PixelCursor cursor(begin, plane); cursor.flat < end; cursor.advance()) {
        const int64_t b = cursor.batch, pixel = cursor.pixel, flat = cursor.flat;
        scalar_t pe_min = 0, ge_min = 0, identity_min = 0;
        int64_t pe_argmin = 0, ge_argmin = 0;
        for (int64_t s = 0; s < sources; ++s) {
          const int64_t at = (b * sources + s) * plane + pixel;
          // eq. 10-11: dynamic where the rigid errors exceed eta times the dynamic ones.
          bool dynamic = pe_d != nullptr && pe_r[at] > margin * pe_d[at];
          if (dynamic && ge_d != nullptr) dynamic = ge_r[at] > margin * ge_d[at];
          dynamic_out[at] = dynamic ? scalar_t(1) : scalar_t(0);
          const scalar_t pe_selected = dynamic ? pe_d[at] : pe_r[at];
          if (s == 0 || replaces_minimum(pe_selected, pe_min)) {
            pe_min = pe_selected;
            pe_argmin = s;
          }
          if (has_ge) {
            const scalar_t ge_selected = (dynamic && ge_d != nullptr) ? ge_d[at] : ge_r[at];
            if (s == 0 || replaces_minimum(ge_selected, ge_min)) {
              ge_min = ge_selected;
              ge_argmin = s;
            }
          }
          if (pe_id != nullptr && (s == 0 || replaces_minimum(pe_id[at], identity_min))) identity_min = pe_id[at];
        }
        // Monodepth2's auto-mask (strict): keep pixels the warp explains better than no motion.
        const scalar_t keep = (pe_id == nullptr || pe_min < identity_min) ? scalar_t(1) : scalar_t(0);
        const int64_t out = b * plane + pixel;
        auto_out[out] = keep;
        pe_out[out] = keep * pe_min;
        pe_index_out[out] = pe_argmin;
        if (has_ge) {
          ge_out[out] = keep * ge_min;
          ge_index_out[out] = ge_argmin;
        }
      }
    });
  });
  return {pe, ge, auto_mask, dynamic_mask, pe_index, ge_index};
}

// grad_pe/grad_ge (B,1,H,W) go to the selected (rigid or dynamic) entry of the argmin source,
// scaled by the auto-mask; every other entry gets 0.
std::tuple<at::Tensor, at::Tensor, at::Tensor, at::Tensor> auto_select_backward_cpu(
    const at::Tensor& grad_pe_in, const at::Tensor& grad_ge_in, const at::Tensor& auto_mask_in,
    const at::Tensor& dynamic_mask_in, const at::Tensor& pe_index_in, const at::Tensor& ge_index_in,
    std::array<bool, 4> output_mask) {
  TORCH_CHECK(dynamic_mask_in.dim() == 4 && grad_pe_in.numel() * dynamic_mask_in.size(1) == dynamic_mask_in.numel() &&
                  auto_mask_in.sizes() == grad_pe_in.sizes() && pe_index_in.sizes() == grad_pe_in.sizes(),
              "auto_select_backward: grad_pe, auto_mask and pe_index must be (B, 1, H, W) for a (B, S, H, W) dynamic_mask");
  TORCH_CHECK(grad_ge_in.numel() == 0 || (grad_ge_in.sizes() == grad_pe_in.sizes() && ge_index_in.sizes() == grad_pe_in.sizes()),
              "auto_select_backward: grad_ge and ge_index must be empty or (B, 1, H, W)");
  const at::Tensor grad_pe = grad_pe_in.contiguous(), auto_mask = auto_mask_in.contiguous();
  const at::Tensor dynamic_mask = dynamic_mask_in.contiguous(), pe_index = pe_index_in.contiguous();
  const bool has_ge = grad_ge_in.numel() > 0;
  const at::Tensor grad_ge = has_ge ? grad_ge_in.contiguous() : at::Tensor();
  const at::Tensor ge_index = has_ge ? ge_index_in.contiguous() : at::Tensor();
  const int64_t batch = dynamic_mask.size(0), sources = dynamic_mask.size(1);
  const int64_t plane = dynamic_mask.size(2) * dynamic_mask.size(3);

  std::array<at::Tensor, 4> grads;
  for (int i = 0; i < 4; ++i) {
    const bool is_ge = i >= 2;
    grads[i] = (output_mask[i] && (!is_ge || has_ge)) ? at::empty_like(dynamic_mask)
               : output_mask[i] ? at::zeros_like(dynamic_mask)
                                : at::empty({0}, dynamic_mask.options());
  }
  AT_DISPATCH_FLOATING_TYPES(dynamic_mask.scalar_type(), "asanet::auto_select_backward", [&] {
    const scalar_t* g_pe = grad_pe.data_ptr<scalar_t>();
    const scalar_t* g_ge = has_ge ? grad_ge.data_ptr<scalar_t>() : nullptr;
    const scalar_t* keep = auto_mask.data_ptr<scalar_t>();
    const scalar_t* dynamic = dynamic_mask.data_ptr<scalar_t>();
    const int64_t* pe_arg = pe_index.data_ptr<int64_t>();
    const int64_t* ge_arg = has_ge ? ge_index.data_ptr<int64_t>() : nullptr;
    std::array<scalar_t*, 4> out;
    for (int i = 0; i < 4; ++i) out[i] = (output_mask[i] && (i < 2 || has_ge)) ? grads[i].data_ptr<scalar_t>() : nullptr;

    at::parallel_for(0, batch * plane, kGrain, [&](int64_t begin, int64_t end) {
      for (PixelCursor cursor(begin, plane); cursor.flat < end; cursor.advance()) {
        const int64_t b = cursor.batch, pixel = cursor.pixel, flat = cursor.flat;
        const scalar_t grad_pe_kept = g_pe[flat] * keep[flat];
        const scalar_t grad_ge_kept = has_ge ? g_ge[flat] * keep[flat] : scalar_t(0);
        for (int64_t s = 0; s < sources; ++s) {
          const int64_t at = (b * sources + s) * plane + pixel;
          const bool is_dynamic = dynamic[at] != scalar_t(0);
          const scalar_t pe_grad = pe_arg[flat] == s ? grad_pe_kept : scalar_t(0);
          if (out[0]) out[0][at] = is_dynamic ? scalar_t(0) : pe_grad;
          if (out[1]) out[1][at] = is_dynamic ? pe_grad : scalar_t(0);
          if (has_ge) {
            const scalar_t ge_grad = ge_arg[flat] == s ? grad_ge_kept : scalar_t(0);
            if (out[2]) out[2][at] = is_dynamic ? scalar_t(0) : ge_grad;
            if (out[3]) out[3][at] = is_dynamic ? ge_grad : scalar_t(0);
          }
        }
      }
    });
  });
  return {grads[0], grads[1], grads[2], grads[3]};
}

}  // namespace

TORCH_LIBRARY_IMPL(asanet, CPU, m) {
  m.impl("auto_select", &auto_select_cpu);
  m.impl("auto_select_backward", &auto_select_backward_cpu);
}

}  // namespace asanet
