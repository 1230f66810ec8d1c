// auto_select on the CPU (SPEC §3.4, paper eq. 10-13): forward and backward kernels.
//
// Per pixel and source s: the dynamic test, the selected errors, their running minima over s
// (ties keep the lowest s; a NaN wins over numbers, as torch.min), and the identity minimum for
// the auto-mask. The errors are random-looking, so every choice is a select, never a branch
// (a mispredicted branch per pixel cost 3x the whole kernel). Each loop body is written once
// over "lanes" (at::vec vectors of pixels, then the remainder one pixel at a time) with the
// sources innermost, so the running minima stay in registers. The source indices are carried
// as floating-point lanes (exact small integers) and widened to int64 only when written:
// mixing 64-bit indices into 32-bit lanes had kept the compiler from vectorising at all.
// Every output element is written by one thread: the result does not depend on the thread count.
//
// Built once per CPU capability (see auto_select_kernels.h); everything lives in the namespace
// named by CPU_CAPABILITY.
#include "auto_select_kernels.h"

#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>
#include <ATen/cpu/vec/vec.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <type_traits>

namespace asanet::cpu {
namespace CPU_CAPABILITY {
namespace {

// Pixels per parallel task.
constexpr int64_t kBlock = 2048;

// Branch-free choice between two scalars: a bit mask instead of a conditional jump.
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

// The operations of the loop bodies on one pixel (Value = scalar_t, Mask = bool) ...
template <typename scalar_t>
struct ScalarLanes {
  using Scalar = scalar_t;
  using Value = scalar_t;
  using Mask = bool;
  static constexpr int64_t kSize = 1;
  static Value load(const scalar_t* at) { return *at; }
  static void store(Value value, scalar_t* at) { *at = value; }
  static Value broadcast(scalar_t value) { return value; }
  static Mask less(Value a, Value b) { return a < b; }
  static Mask is_nan(Value a) { return a != a; }
  static Mask is_number(Value a) { return a == a; }
  static Value select(Mask take_first, Value first, Value second) { return pick(take_first, first, second); }
  static Value indicator(Mask mask) { return static_cast<scalar_t>(mask); }  // 1 or 0
  static Mask equal(Value a, Value b) { return a == b; }
  static Value absolute(Value a) { return std::abs(a); }
  static Value floor(Value a) { return std::floor(a); }
  static void store_index(Value index, int64_t* at) { *at = static_cast<int64_t>(index); }
};

// ... and on a vector of pixels (Mask = all bits set where true).
template <typename scalar_t>
struct VectorLanes {
  using Scalar = scalar_t;
  using Value = at::vec::Vectorized<scalar_t>;
  using Mask = Value;
  static constexpr int64_t kSize = Value::size();
  static Value load(const scalar_t* at) { return Value::loadu(at); }
  static void store(const Value& value, scalar_t* at) { value.store(at); }
  static Value broadcast(scalar_t value) { return Value(value); }
  static Mask less(const Value& a, const Value& b) { return a < b; }
  static Mask is_nan(const Value& a) { return a != a; }
  static Mask is_number(const Value& a) { return a == a; }
  static Mask equal(const Value& a, const Value& b) { return a == b; }
  static Value absolute(const Value& a) { return a.abs(); }
  static Value floor(const Value& a) { return a.floor(); }
  static Value select(const Mask& take_first, const Value& first, const Value& second) {
    return Value::blendv(second, first, take_first);
  }
  static Value indicator(const Mask& mask) { return mask & Value(scalar_t(1)); }
  // Source index lanes (exact small integers) -> the int64 index maps, converted as vectors.
  static void store_index(const Value& index, int64_t* at) {
    if constexpr (sizeof(scalar_t) == sizeof(int64_t)) {
      at::vec::convert_to_int_of_same_size(index).store(at);
    } else {
      const auto wide = at::vec::VecConvert<int64_t, 2, int32_t, 1>::apply(
          at::vec::VectorizedN<int32_t, 1>(at::vec::convert_to_int_of_same_size(index)));
      wide[0].store(at);
      wide[1].store(at + kSize / 2);
    }
  }
};

// torch.min's order: a NaN is smaller than every number; the first of equals wins.
template <typename Lanes>
inline typename Lanes::Mask replaces_minimum(const typename Lanes::Value& candidate,
                                             const typename Lanes::Value& current) {
  return Lanes::less(candidate, current) | (Lanes::is_nan(candidate) & Lanes::is_number(current));
}

// Runs body(lanes, b, pixel) over every pixel of every batch element: vectors of pixels, then
// the rest one by one, in parallel over blocks of kBlock pixels of one batch element.
template <typename scalar_t, typename Body>
void for_each_pixel(int64_t batch, int64_t plane, const Body& body) {
  const int64_t blocks_per_plane = (plane + kBlock - 1) / kBlock;
  at::parallel_for(0, batch * blocks_per_plane, 1, [&](int64_t begin, int64_t end) {
    for (int64_t block = begin; block < end; ++block) {
      const int64_t b = block / blocks_per_plane, first = (block % blocks_per_plane) * kBlock;
      const int64_t last = std::min(first + kBlock, plane);
      int64_t pixel = first;
      for (; pixel + VectorLanes<scalar_t>::kSize <= last; pixel += VectorLanes<scalar_t>::kSize) {
        body(VectorLanes<scalar_t>{}, b, pixel);
      }
      for (; pixel < last; ++pixel) body(ScalarLanes<scalar_t>{}, b, pixel);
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

template <typename scalar_t>
struct SelectionOutputs {
  scalar_t* pe;
  scalar_t* ge;  // nullptr without ge inputs, like ge_index and ge_route
  scalar_t* auto_mask;
  scalar_t* dynamic_mask;
  int64_t* pe_index;
  int64_t* ge_index;
  scalar_t* pe_route;
  scalar_t* ge_route;
};

// The routes saved for the backward, one value per pixel: +-(2 (s + 1) + keep) with s the
// selected source, keep the auto-mask (0 or 1), negative where the selected entry is the
// dynamic one. Exact small integers in scalar_t; the backward reads one route instead of the
// auto-mask, an int64 index map and the (B, S, H, W) dynamic mask.
template <typename L>
inline typename L::Value encode_route(const typename L::Value& source, const typename L::Value& keep,
                                      const typename L::Value& dynamic) {
  using Value = typename L::Value;
  using S = typename L::Scalar;
  const Value zero = L::broadcast(S(0));
  const Value magnitude = L::broadcast(S(2)) * (source + L::broadcast(S(1))) + keep;
  return L::select(L::less(zero, dynamic), zero - magnitude, magnitude);
}

// The running minimum over sources of one selected error: its value, source and whether the
// selected entry is the dynamic one (0 or 1).
template <typename L>
struct RunningMinimum {
  using Value = typename L::Value;
  Value value, source, dynamic;

  void update(int64_t s, const Value& candidate, const Value& candidate_dynamic) {
    if (s == 0) {
      value = candidate;
      source = L::broadcast(typename L::Scalar(0));
      dynamic = candidate_dynamic;
      return;
    }
    const auto take = replaces_minimum<L>(candidate, value);
    value = L::select(take, candidate, value);
    source = L::select(take, L::broadcast(static_cast<typename L::Scalar>(s)), source);
    dynamic = L::select(take, candidate_dynamic, dynamic);
  }
};

template <typename scalar_t, bool kIdentity, bool kDynamic, bool kGe, bool kGeDynamic>
void auto_select_forward_kernel(const ErrorPointers& in, int64_t batch, int64_t sources, int64_t plane,
                                scalar_t margin, const SelectionOutputs<scalar_t>& outputs) {
  scalar_t* pe_out = outputs.pe;
  scalar_t* ge_out = outputs.ge;
  scalar_t* auto_out = outputs.auto_mask;
  scalar_t* dynamic_out = outputs.dynamic_mask;
  const auto* pe_r = static_cast<const scalar_t*>(in.pe_rigid);
  const auto* pe_id = static_cast<const scalar_t*>(in.pe_identity);
  const auto* pe_d = static_cast<const scalar_t*>(in.pe_dynamic);
  const auto* ge_r = static_cast<const scalar_t*>(in.ge_rigid);
  const auto* ge_d = static_cast<const scalar_t*>(in.ge_dynamic);

  for_each_pixel<scalar_t>(batch, plane, [&](auto lanes, int64_t b, int64_t pixel) {
    using L = decltype(lanes);
    using Value = typename L::Value;
    const Value zero = L::broadcast(scalar_t(0)), eta = L::broadcast(margin);
    RunningMinimum<L> pe_min{zero, zero, zero}, ge_min{zero, zero, zero};
    Value identity_min = zero;
    for (int64_t s = 0; s < sources; ++s) {
      const int64_t at = (b * sources + s) * plane + pixel;
      // eq. 10-11: dynamic where the rigid errors exceed eta times the dynamic ones.
      typename L::Mask dynamic{};
      const Value pe_rigid = L::load(pe_r + at);
      if (kDynamic) dynamic = L::less(eta * L::load(pe_d + at), pe_rigid);
      if (kGeDynamic) dynamic = dynamic & L::less(eta * L::load(ge_d + at), L::load(ge_r + at));
      const Value is_dynamic = kDynamic ? L::indicator(dynamic) : zero;
      L::store(is_dynamic, dynamic_out + at);
      pe_min.update(s, kDynamic ? L::select(dynamic, L::load(pe_d + at), pe_rigid) : pe_rigid, is_dynamic);
      if (kGe) {
        const Value ge_rigid = L::load(ge_r + at);
        ge_min.update(s, kGeDynamic ? L::select(dynamic, L::load(ge_d + at), ge_rigid) : ge_rigid, is_dynamic);
      }
      if (kIdentity) {
        const Value identity = L::load(pe_id + at);
        identity_min = s == 0 ? identity : L::select(replaces_minimum<L>(identity, identity_min), identity, identity_min);
      }
    }
    // Monodepth2's auto-mask (strict): keep pixels the warp explains better than no motion.
    // keep * minimum (not a select): a NaN minimum stays NaN, as in the reference.
    const Value keep = kIdentity ? L::indicator(L::less(pe_min.value, identity_min)) : L::broadcast(scalar_t(1));
    const int64_t out = b * plane + pixel;
    L::store(keep, auto_out + out);
    L::store(keep * pe_min.value, pe_out + out);
    L::store_index(pe_min.source, outputs.pe_index + out);
    L::store(encode_route<L>(pe_min.source, keep, pe_min.dynamic), outputs.pe_route + out);
    if (kGe) {
      L::store(keep * ge_min.value, ge_out + out);
      L::store_index(ge_min.source, outputs.ge_index + out);
      L::store(encode_route<L>(ge_min.source, keep, ge_min.dynamic), outputs.ge_route + out);
    }
  });
}

void auto_select_forward(const at::Tensor& pe_rigid, const at::Tensor& pe_identity, const at::Tensor& pe_dynamic,
                         const at::Tensor& ge_rigid, const at::Tensor& ge_dynamic, double eta, const at::Tensor& pe,
                         const at::Tensor& ge, const at::Tensor& auto_mask, const at::Tensor& dynamic_mask,
                         const at::Tensor& pe_index, const at::Tensor& ge_index, const at::Tensor& pe_route,
                         const at::Tensor& ge_route) {
  const int64_t batch = pe_rigid.size(0), sources = pe_rigid.size(1);
  const int64_t plane = pe_rigid.size(2) * pe_rigid.size(3);
  const bool has_identity = pe_identity.defined(), has_dynamic = pe_dynamic.defined();
  const bool has_ge = ge_rigid.defined(), has_ge_dynamic = ge_dynamic.defined();
  AT_DISPATCH_FLOATING_TYPES(pe_rigid.scalar_type(), "asanet::auto_select", [&] {
    const ErrorPointers in{pe_rigid.data_ptr(), has_identity ? pe_identity.data_ptr() : nullptr,
                           has_dynamic ? pe_dynamic.data_ptr() : nullptr, has_ge ? ge_rigid.data_ptr() : nullptr,
                           has_ge_dynamic ? ge_dynamic.data_ptr() : nullptr};
    const SelectionOutputs<scalar_t> outputs{
        pe.mutable_data_ptr<scalar_t>(),
        has_ge ? ge.mutable_data_ptr<scalar_t>() : nullptr,
        auto_mask.mutable_data_ptr<scalar_t>(),
        dynamic_mask.mutable_data_ptr<scalar_t>(),
        pe_index.mutable_data_ptr<int64_t>(),
        has_ge ? ge_index.mutable_data_ptr<int64_t>() : nullptr,
        pe_route.mutable_data_ptr<scalar_t>(),
        has_ge ? ge_route.mutable_data_ptr<scalar_t>() : nullptr,
    };
    const auto run = [&](auto identity, auto dynamic, auto with_ge, auto ge_dynamic_flag) {
      auto_select_forward_kernel<scalar_t, decltype(identity)::value, decltype(dynamic)::value,
                                 decltype(with_ge)::value, decltype(ge_dynamic_flag)::value>(
          in, batch, sources, plane, static_cast<scalar_t>(eta), outputs);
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

void auto_select_backward(const at::Tensor& grad_pe, const at::Tensor& grad_ge, const at::Tensor& pe_route,
                          const at::Tensor& ge_route, int64_t sources, const std::array<at::Tensor, 4>& grads) {
  const int64_t batch = pe_route.size(0), plane = pe_route.size(2) * pe_route.size(3);
  const bool has_ge = grad_ge.defined();
  // A (B) gradient holds one value per batch element (numel B; for H = W = 1 both layouts agree).
  const bool pe_per_batch = grad_pe.numel() == batch, ge_per_batch = has_ge && grad_ge.numel() == batch;
  AT_DISPATCH_FLOATING_TYPES(pe_route.scalar_type(), "asanet::auto_select_backward", [&] {
    const scalar_t* g_pe = grad_pe.const_data_ptr<scalar_t>();
    const scalar_t* g_ge = has_ge ? grad_ge.const_data_ptr<scalar_t>() : nullptr;
    const scalar_t* pe_routes = pe_route.const_data_ptr<scalar_t>();
    const scalar_t* ge_routes = has_ge ? ge_route.const_data_ptr<scalar_t>() : nullptr;
    std::array<scalar_t*, 4> out{};
    for (int i = 0; i < 4; ++i) out[i] = grads[i].defined() ? grads[i].mutable_data_ptr<scalar_t>() : nullptr;

    // One pass routes both (B,1,H,W) gradients, scaled by the auto-mask, into the rigid or
    // dynamic entry of their selected source; every other entry gets exactly 0 (selects, as
    // torch.where and the min backward do: a NaN gradient stays where it belongs). The output
    // pointers are the same for every pixel, so their tests are perfectly predicted.
    for_each_pixel<scalar_t>(batch, plane, [&](auto lanes, int64_t b, int64_t pixel) {
      using L = decltype(lanes);
      using Value = typename L::Value;
      const Value zero = L::broadcast(scalar_t(0)), half = L::broadcast(scalar_t(0.5));
      const int64_t single = b * plane + pixel;
      // Decodes +-(2 (s + 1) + keep): s + 1, keep and whether the entry is dynamic.
      const auto decode = [&](const scalar_t* routes, const scalar_t* grad, bool per_batch, Value& source_plus_one,
                              Value& kept, typename L::Mask& dynamic) {
        const Value route = L::load(routes + single);
        const Value halved = L::absolute(route) * half;
        source_plus_one = L::floor(halved);
        const Value keep = (halved - source_plus_one) * L::broadcast(scalar_t(2));
        kept = (per_batch ? L::broadcast(grad[b]) : L::load(grad + single)) * keep;
        dynamic = L::less(route, zero);
      };
      Value pe_source, pe_kept, ge_source = zero, ge_kept = zero;
      typename L::Mask pe_dynamic{}, ge_dynamic{};
      decode(pe_routes, g_pe, pe_per_batch, pe_source, pe_kept, pe_dynamic);
      if (has_ge) decode(ge_routes, g_ge, ge_per_batch, ge_source, ge_kept, ge_dynamic);
      for (int64_t s = 0; s < sources; ++s) {
        const int64_t at = (b * sources + s) * plane + pixel;
        const Value source = L::broadcast(static_cast<scalar_t>(s + 1));
        const Value pe_selected = L::select(L::equal(pe_source, source), pe_kept, zero);
        if (out[0]) L::store(L::select(pe_dynamic, zero, pe_selected), out[0] + at);
        if (out[1]) L::store(L::select(pe_dynamic, pe_selected, zero), out[1] + at);
        if (has_ge) {
          const Value ge_selected = L::select(L::equal(ge_source, source), ge_kept, zero);
          if (out[2]) L::store(L::select(ge_dynamic, zero, ge_selected), out[2] + at);
          if (out[3]) L::store(L::select(ge_dynamic, ge_selected, zero), out[3] + at);
        }
      }
    });
  });
}

}  // namespace

AutoSelectKernels auto_select_kernels() { return {&auto_select_forward, &auto_select_backward}; }

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu
