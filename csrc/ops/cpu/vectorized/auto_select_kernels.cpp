// auto_select on the CPU (SPEC §3.4, paper eq. 10-13): forward and backward kernels.
//
// Per pixel and source s: the dynamic test, the selected errors, their running minima over s
// (ties keep the lowest s; a NaN wins over numbers, as torch.min), and the identity minimum for
// the auto-mask. The errors are random-looking, so every choice is a select, never a branch
// (a mispredicted branch per pixel cost 3x the whole kernel); the loops run over contiguous
// blocks of pixels, sources outermost, so that the compiler vectorises them. Every output
// element is written by one thread: the result does not depend on the thread count.
//
// Built once per CPU capability (see auto_select_kernels.h); everything lives in the namespace
// named by CPU_CAPABILITY.
#include "auto_select_kernels.h"

#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>

#include <algorithm>
#include <array>
#include <cstdint>
#include <cstring>
#include <type_traits>

namespace asanet::cpu {
namespace CPU_CAPABILITY {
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

void auto_select_forward(const at::Tensor& pe_rigid, const at::Tensor& pe_identity, const at::Tensor& pe_dynamic,
                         const at::Tensor& ge_rigid, const at::Tensor& ge_dynamic, double eta, const at::Tensor& pe,
                         const at::Tensor& ge, const at::Tensor& auto_mask, const at::Tensor& dynamic_mask,
                         const at::Tensor& pe_index, const at::Tensor& ge_index) {
  const int64_t batch = pe_rigid.size(0), sources = pe_rigid.size(1);
  const int64_t plane = pe_rigid.size(2) * pe_rigid.size(3);
  const bool has_identity = pe_identity.defined(), has_dynamic = pe_dynamic.defined();
  const bool has_ge = ge_rigid.defined(), has_ge_dynamic = ge_dynamic.defined();
  AT_DISPATCH_FLOATING_TYPES(pe_rigid.scalar_type(), "asanet::auto_select", [&] {
    const ErrorPointers in{pe_rigid.data_ptr(), has_identity ? pe_identity.data_ptr() : nullptr,
                           has_dynamic ? pe_dynamic.data_ptr() : nullptr, has_ge ? ge_rigid.data_ptr() : nullptr,
                           has_ge_dynamic ? ge_dynamic.data_ptr() : nullptr};
    scalar_t* ge_out = has_ge ? ge.mutable_data_ptr<scalar_t>() : nullptr;
    int64_t* ge_index_out = has_ge ? ge_index.mutable_data_ptr<int64_t>() : nullptr;
    const auto run = [&](auto identity, auto dynamic, auto with_ge, auto ge_dynamic_flag) {
      auto_select_forward_kernel<scalar_t, decltype(identity)::value, decltype(dynamic)::value,
                                 decltype(with_ge)::value, decltype(ge_dynamic_flag)::value>(
          in, batch, sources, plane, static_cast<scalar_t>(eta), pe.mutable_data_ptr<scalar_t>(), ge_out,
          auto_mask.mutable_data_ptr<scalar_t>(), dynamic_mask.mutable_data_ptr<scalar_t>(), pe_index.mutable_data_ptr<int64_t>(),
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
}

void auto_select_backward(const at::Tensor& grad_pe, const at::Tensor& grad_ge, const at::Tensor& auto_mask,
                          const at::Tensor& dynamic_mask, const at::Tensor& pe_index, const at::Tensor& ge_index,
                          const std::array<at::Tensor, 4>& grads) {
  const int64_t batch = dynamic_mask.size(0), sources = dynamic_mask.size(1);
  const int64_t plane = dynamic_mask.size(2) * dynamic_mask.size(3);
  const bool has_ge = grad_ge.defined();
  std::array<bool, 4> computed;
  for (int i = 0; i < 4; ++i) computed[i] = grads[i].defined();
  AT_DISPATCH_FLOATING_TYPES(dynamic_mask.scalar_type(), "asanet::auto_select_backward", [&] {
    const scalar_t* g_pe = grad_pe.mutable_data_ptr<scalar_t>();
    const scalar_t* g_ge = has_ge ? grad_ge.data_ptr<scalar_t>() : nullptr;
    const scalar_t* keep = auto_mask.data_ptr<scalar_t>();
    const scalar_t* dynamic = dynamic_mask.data_ptr<scalar_t>();
    const int64_t* pe_arg = pe_index.data_ptr<int64_t>();
    const int64_t* ge_arg = has_ge ? ge_index.data_ptr<int64_t>() : nullptr;
    std::array<scalar_t*, 4> out{};
    for (int i = 0; i < 4; ++i) out[i] = computed[i] ? grads[i].mutable_data_ptr<scalar_t>() : nullptr;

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
}

}  // namespace

AutoSelectKernels auto_select_kernels() { return {&auto_select_forward, &auto_select_backward}; }

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu
