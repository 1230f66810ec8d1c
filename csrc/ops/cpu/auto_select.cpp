// CPU kernels of asanet::auto_select and asanet::auto_select_backward (SPEC §3.4, paper eq. 10-13).
//
// Per pixel and source s: the dynamic test, the selected errors, their running minima over s
// (ties keep the lowest s; a NaN wins over numbers, as torch.min), and the identity minimum for
// the auto-mask. The errors are random-looking, so every choice is a select, never a branch
// (a mispredicted branch per pixel cost 3x the whole kernel); the loops run over
// contiguous blocks of pixels, sources outermost, so that the compiler vectorises them. Every
// output element is written by one thread: the result does not depend on the thread count.
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>
#include <torch/library.h>

#include <algorithm>
#include <array>
#include <cstdint>
#include <cstring>

namespace asanet {
namespace {

// Pixels per block: the running minima of a block stay in L1.
constexpr int64_t kBlock = 512;

template <typename scalar_t>
inline bool is_nan(scalar_t value) {
  return value != value;
}

// Branch-free choice between two values: a bit mask instead of a conditional jump, which the
// compiler keeps branch-free (and vectorises) even without AVX2 blend instructions.
template <typename scalar_t>
struct SameSizeUnsigned;
template <>
struct SameSizeUnsigned<float> { using type = uint32_t; };
template <>
struct SameSizeUnsigned<double> { using type = uint64_t; };

template <typename scalar_t>
inline scalar_t pick(bool take_first, scalar_t first, scalar_t second) {
  using Bits = typename SameSizeUnsigned<scalar_t>::type;
  Bits first_bits, second_bits;
  std::memcpy(&first_bits, &first, sizeof(first));
  std::memcpy(&second_bits, &second, sizeof(second));
  const Bits mask = Bits(0) - Bits(take_first);
  const Bits result_bits = (first_bits & mask) | (second_bits & ~mask);
  scalar_t result;
  std::memcpy(&result, &result_bits, sizeof(result));
  return result;
}

inline int64_t pick(bool take_first, int64_t first, int64_t second) {
  const int64_t mask = -static_cast<int64_t>(take_first);
  return (first & mask) | (second & ~mask);
}

// torch.min's order: a NaN is smaller than every number; the first of equals wins.
template <typename scalar_t>
inline bool replaces_minimum(scalar_t candidate, scalar_t current) {
  return (candidate < current) | (is_nan(candidate) & !is_nan(current));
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

// Calls body(b, first_pixel, count) for blocks of at most kBlock pixels of one batch element,
// in parallel over blocks.
template <typename Body>
void for_each_block(int64_t batch, int64_t plane, const Body& body) {
  const int64_t blocks_per_plane = (plane + kBlock - 1) / kBlock;
  at::parallel_for(0, batch * blocks_per_plane, 8, [&](int64_t begin, int64_t end) {
    for (int64_t block = begin; block < end; ++block) {
      const int64_t b = block / blocks_per_plane, first = (block % blocks_per_plane) * kBlock;
      body(b, first, std::min(kBlock, plane - first));
    }
  });
}

struct ErrorPointers {
  const void* pe_rigid;
  const void* pe_identity;
  const void* pe_dynamic;
  const void* ge_rigid;
  const void* ge_dynamic;
};

template <typename scalar_t, bool kIdentity, bool kDynamic, bool kGe, bool kGeDynamic>
void auto_select_forward_kernel(const ErrorPointers& in, int64_t batch, int64_t sources, int64_t plane,
                                scalar_t margin, scalar_t* pe_out, scalar_t* ge_out, scalar_t* auto_out,
                                scalar_t* dynamic_out, int64_t* pe_index_out, int64_t* ge_index_out) {
  const auto* pe_r = static_cast<const scalar_t*>(in.pe_rigid);
  const auto* pe_id = static_cast<const scalar_t*>(in.pe_identity);
  const auto* pe_d = static_cast<const scalar_t*>(in.pe_dynamic);
  const auto* ge_r = static_cast<const scalar_t*>(in.ge_rigid);
  const auto* ge_d = static_cast<const scalar_t*>(in.ge_dynamic);

  for_each_block(batch, plane, [&](int64_t b, int64_t first, int64_t count) {
    scalar_t pe_min[kBlock], ge_min[kBlock], identity_min[kBlock];
    int64_t pe_arg[kBlock], ge_arg[kBlock];
    for (int64_t s = 0; s < sources; ++s) {
      const int64_t offset = (b * sources + s) * plane + first;
      for (int64_t i = 0; i < count; ++i) {
        const int64_t at = offset + i;
        // eq. 10-11: dynamic where the rigid errors exceed eta times the dynamic ones.
        bool dynamic = false;
        if (kDynamic) dynamic = pe_r[at] > margin * pe_d[at];
        if (kGeDynamic) dynamic = dynamic & (ge_r[at] > margin * ge_d[at]);
        dynamic_out[at] = static_cast<scalar_t>(dynamic);
        const scalar_t pe_selected = kDynamic ? pick(dynamic, pe_d[at], pe_r[at]) : pe_r[at];
        const bool pe_take = (s == 0) | replaces_minimum(pe_selected, pe_min[i]);
        pe_min[i] = pick(pe_take, pe_selected, pe_min[i]);
        pe_arg[i] = pick(pe_take, s, pe_arg[i]);
        if (kGe) {
          const scalar_t ge_selected = kGeDynamic ? pick(dynamic, ge_d[at], ge_r[at]) : ge_r[at];
          const bool ge_take = (s == 0) | replaces_minimum(ge_selected, ge_min[i]);
          ge_min[i] = pick(ge_take, ge_selected, ge_min[i]);
          ge_arg[i] = pick(ge_take, s, ge_arg[i]);
        }
        if (kIdentity) {
          const bool identity_take = (s == 0) | replaces_minimum(pe_id[at], identity_min[i]);
          identity_min[i] = pick(identity_take, pe_id[at], identity_min[i]);
        }
      }
    }
    const int64_t out = b * plane + first;
    for (int64_t i = 0; i < count; ++i) {
      // Monodepth2's auto-mask (strict): keep pixels the warp explains better than no motion.
      const scalar_t keep = static_cast<scalar_t>(!kIdentity || pe_min[i] < identity_min[i]);
      auto_out[out + i] = keep;
      pe_out[out + i] = keep * pe_min[i];
      pe_index_out[out + i] = pe_arg[i];
      if (kGe) {
        ge_out[out + i] = keep * ge_min[i];
        ge_index_out[out + i] = ge_arg[i];
      }
    }
  });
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
  const bool has_identity = pe_identity.defined(), has_dynamic = pe_dynamic.defined();
  const bool has_ge = ge_rigid.defined(), has_ge_dynamic = ge_dynamic.defined();
  const auto options = pe_rigid.options();
  const std::vector<int64_t> single_shape = {batch, 1, pe_rigid.size(2), pe_rigid.size(3)};

  at::Tensor pe = at::empty(single_shape, options);
  at::Tensor auto_mask = at::empty(single_shape, options);
  at::Tensor dynamic_mask = at::empty_like(pe_rigid);
  at::Tensor pe_index = at::empty(single_shape, options.dtype(at::kLong));
  at::Tensor ge = has_ge ? at::empty(single_shape, options) : at::empty({0}, options);
  at::Tensor ge_index = at::empty(has_ge ? single_shape : std::vector<int64_t>{0}, options.dtype(at::kLong));

  AT_DISPATCH_FLOATING_TYPES(pe_rigid.scalar_type(), "asanet::auto_select", [&] {
    const ErrorPointers in{pe_rigid.data_ptr(), has_identity ? pe_identity.data_ptr() : nullptr,
                           has_dynamic ? pe_dynamic.data_ptr() : nullptr, has_ge ? ge_rigid.data_ptr() : nullptr,
                           has_ge_dynamic ? ge_dynamic.data_ptr() : nullptr};
    scalar_t* ge_out = has_ge ? ge.data_ptr<scalar_t>() : nullptr;
    int64_t* ge_index_out = has_ge ? ge_index.data_ptr<int64_t>() : nullptr;
    const auto run = [&](auto identity, auto dynamic, auto with_ge, auto ge_dynamic_flag) {
      auto_select_forward_kernel<scalar_t, decltype(identity)::value, decltype(dynamic)::value,
                                 decltype(with_ge)::value, decltype(ge_dynamic_flag)::value>(
          in, batch, sources, plane, static_cast<scalar_t>(eta), pe.data_ptr<scalar_t>(), ge_out,
          auto_mask.data_ptr<scalar_t>(), dynamic_mask.data_ptr<scalar_t>(), pe_index.data_ptr<int64_t>(),
          ge_index_out);
    };
    using Yes = std::true_type;
    using No = std::false_type;
    // The valid combinations of inputs (ge_dynamic implies ge_rigid and pe_dynamic).
    const auto with_identity = [&](auto identity) {
      if (has_ge_dynamic) return run(identity, Yes{}, Yes{}, Yes{});
      if (has_dynamic && has_ge) return run(identity, Yes{}, Yes{}, No{});
      if (has_dynamic) return run(identity, Yes{}, No{}, No{});
      if (has_ge) return run(identity, No{}, Yes{}, No{});
      return run(identity, No{}, No{}, No{});
    };
    if (has_identity) {
      with_identity(Yes{});
    } else {
      with_identity(No{});
    }
  });
  return {pe, ge, auto_mask, dynamic_mask, pe_index, ge_index};
}

// grad_pe/grad_ge (B,1,H,W) go to the selected (rigid or dynamic) entry of the argmin source,
// scaled by the auto-mask; every other entry gets exactly 0 (selects, as torch.where and the
// min backward do: a NaN gradient stays where it belongs).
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

  // Without ge inputs there is no ge gradient to route: asked-for ge gradients are zeros.
  std::array<at::Tensor, 4> grads;
  std::array<bool, 4> computed;
  for (int i = 0; i < 4; ++i) {
    computed[i] = output_mask[i] && (i < 2 || has_ge);
    grads[i] = computed[i] ? at::empty_like(dynamic_mask)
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
    std::array<scalar_t*, 4> out{};
    for (int i = 0; i < 4; ++i) out[i] = computed[i] ? grads[i].data_ptr<scalar_t>() : nullptr;

    // Routes one (B,1,H,W) gradient into the rigid / dynamic entries of the argmin source.
    const auto route = [&](const scalar_t* grad, const int64_t* arg, scalar_t* rigid_out, scalar_t* dynamic_out) {
      if (rigid_out == nullptr && dynamic_out == nullptr) return;
      for_each_block(batch, plane, [&](int64_t b, int64_t first, int64_t count) {
        const int64_t single = b * plane + first;
        for (int64_t s = 0; s < sources; ++s) {
          const int64_t offset = (b * sources + s) * plane + first;
          for (int64_t i = 0; i < count; ++i) {
            const scalar_t kept = grad[single + i] * keep[single + i];
            const scalar_t selected = pick(arg[single + i] == s, kept, scalar_t(0));
            const bool is_dynamic = dynamic[offset + i] != scalar_t(0);
            if (rigid_out) rigid_out[offset + i] = pick(is_dynamic, scalar_t(0), selected);
            if (dynamic_out) dynamic_out[offset + i] = pick(is_dynamic, selected, scalar_t(0));
          }
        }
      });
    };
    route(g_pe, pe_arg, out[0], out[1]);
    if (has_ge) route(g_ge, ge_arg, out[2], out[3]);
  });
  return {grads[0], grads[1], grads[2], grads[3]};
}

}  // namespace

TORCH_LIBRARY_IMPL(asanet, CPU, m) {
  m.impl("auto_select", &auto_select_cpu);
  m.impl("auto_select_backward", &auto_select_backward_cpu);
}

}  // namespace asanet
