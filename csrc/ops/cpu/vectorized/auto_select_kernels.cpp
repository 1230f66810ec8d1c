// auto_select on the CPU (docs/operators.md#auto_select, paper eq. 10-13): forward and backward
// kernels.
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
#include <cstdint>
#include <cstring>
#include <type_traits>

#include "common/chunk_queue.h"
#include "common/streaming_store.h"

namespace asanet::cpu {
namespace CPU_CAPABILITY {
namespace {

// Pixels per block of the pixel loop, and blocks per chunk of parallel work.
constexpr int64_t kBlock = 2048, kBlocksPerChunk = 8;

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

// The route saved for the backward, one int32 per pixel (what the backward needs instead of the
// auto-mask, the int64 index maps and the (B, S, H, W) dynamic mask):
//   bit 0         keep: the auto-mask, 0 or 1
//   bits 1 - 15   2 s + d of the pe minimum: its source s and d = 1 where it is the dynamic entry
//   bits 16 - 30  2 s + d of the ge minimum (0 without ge inputs)
// so s < 2^14 (kMaxAutoSelectSources). The forward builds it from exact small integers in scalar_t
// lanes: low = keep + 2 (2 s + d) (bits 0 - 15) and high = 2 s + d (bits 16 - 30).
constexpr int32_t kRouteHighShift = 16;
constexpr int32_t kRouteHighUnit = 1 << kRouteHighShift;
constexpr int32_t kRouteKeyMask = (1 << 15) - 1;  // 15 bits of one key, 2 s + d

// The operations of the loop bodies on one pixel (Value = scalar_t, Mask = bool) ...
template <typename scalar_t>
struct ScalarLanes {
  using Scalar = scalar_t;
  using Value = scalar_t;
  using Mask = bool;
  static constexpr int64_t kSize = 1;
  static Value load(const scalar_t* at) { return *at; }
  static void store(Value value, scalar_t* at) { *at = value; }
  static void store(Value value, scalar_t* at, bool /*stream*/) { *at = value; }
  static Value broadcast(scalar_t value) { return value; }
  static Mask less(Value a, Value b) { return a < b; }
  static Mask is_nan(Value a) { return a != a; }
  static Mask is_number(Value a) { return a == a; }
  static Value select(Mask take_first, Value first, Value second) { return pick(take_first, first, second); }
  static Value indicator(Mask mask) { return static_cast<scalar_t>(mask); }  // 1 or 0
  static Mask equal(Value a, Value b) { return a == b; }
  static void store_index(Value index, int64_t* at, bool /*stream*/) { *at = static_cast<int64_t>(index); }
  static void store_route(Value low, Value high, int32_t* at, bool /*stream*/ = false) {
    *at = static_cast<int32_t>(low) + static_cast<int32_t>(high) * kRouteHighUnit;
  }
  static void load_route(const int32_t* at, Value& keep, Value& pe_key, Value& ge_key) {
    keep = static_cast<scalar_t>(*at & 1);
    pe_key = static_cast<scalar_t>((*at >> 1) & kRouteKeyMask);
    ge_key = static_cast<scalar_t>(*at >> kRouteHighShift);
  }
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
  //! Streamed where `stream` (common/streaming_store.h: aligned full vectors).
  static void store(const Value& value, scalar_t* at, bool stream) { store_output(at, value, stream); }
  static Value broadcast(scalar_t value) { return Value(value); }
  static Mask less(const Value& a, const Value& b) { return a < b; }
  static Mask is_nan(const Value& a) { return a != a; }
  static Mask is_number(const Value& a) { return a == a; }
  static Mask equal(const Value& a, const Value& b) { return a == b; }
  static Value select(const Mask& take_first, const Value& first, const Value& second) {
    return Value::blendv(second, first, take_first);
  }
  static Value indicator(const Mask& mask) { return mask & Value(scalar_t(1)); }
  // Source index lanes (exact small integers) -> the int64 index maps, converted as vectors.
  static void store_index(const Value& index, int64_t* at, bool stream) {
    if constexpr (sizeof(scalar_t) == sizeof(int64_t)) {
      store_output(at, at::vec::convert_to_int_of_same_size(index), stream);
    } else {
      const auto wide = at::vec::VecConvert<int64_t, 2, int32_t, 1>::apply(
          at::vec::VectorizedN<int32_t, 1>(at::vec::convert_to_int_of_same_size(index)));
      store_output(at, wide[0], stream);
      store_output(at + kSize / 2, wide[1], stream);
    }
  }
  // float lanes convert to int32 lanes of the same width; double lanes go through the scalars.
  static void store_route(const Value& low, const Value& high, int32_t* at, bool stream) {
    if constexpr (std::is_same_v<scalar_t, float>) {
      using Int = at::vec::Vectorized<int32_t>;
      const Int route = at::vec::convert_to_int_of_same_size(low) +
                        at::vec::convert_to_int_of_same_size(high * Value(scalar_t(kRouteHighUnit)));
      store_output(at, route, stream);
    } else {
      scalar_t lows[kSize], highs[kSize];
      low.store(lows);
      high.store(highs);
      for (int64_t i = 0; i < kSize; ++i) ScalarLanes<scalar_t>::store_route(lows[i], highs[i], at + i);
    }
  }
  static void load_route(const int32_t* at, Value& keep, Value& pe_key, Value& ge_key) {
    if constexpr (std::is_same_v<scalar_t, float>) {
      using Int = at::vec::Vectorized<int32_t>;
      const Int route = Int::loadu(at);
      keep = at::vec::convert_to_fp_of_same_size<scalar_t>(route & Int(1));
      pe_key = at::vec::convert_to_fp_of_same_size<scalar_t>((route >> Int(1)) & Int(kRouteKeyMask));
      ge_key = at::vec::convert_to_fp_of_same_size<scalar_t>(route >> Int(kRouteHighShift));
    } else {
      scalar_t keeps[kSize], pe_keys[kSize], ge_keys[kSize];
      for (int64_t i = 0; i < kSize; ++i) ScalarLanes<scalar_t>::load_route(at + i, keeps[i], pe_keys[i], ge_keys[i]);
      keep = Value::loadu(keeps);
      pe_key = Value::loadu(pe_keys);
      ge_key = Value::loadu(ge_keys);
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
// the rest one by one, in parallel over blocks of kBlock pixels of one batch element, handed out
// kBlocksPerChunk at a time (common/chunk_queue.h).
template <typename scalar_t, typename Body>
void for_each_pixel(int64_t batch, int64_t plane, const Body& body) {
  const int64_t blocks_per_plane = (plane + kBlock - 1) / kBlock;
  const int64_t blocks = batch * blocks_per_plane;
  parallel_for_chunks(blocks, balanced_chunk(blocks, kBlocksPerChunk, 1), [&](ChunkQueue& chunks) {
    for (int64_t begin, end; chunks.next(begin, end);) {
      for (int64_t block = begin; block < end; ++block) {
        const int64_t b = block / blocks_per_plane, first = (block % blocks_per_plane) * kBlock;
        const int64_t last = std::min(first + kBlock, plane);
        int64_t pixel = first;
        for (; pixel + VectorLanes<scalar_t>::kSize <= last; pixel += VectorLanes<scalar_t>::kSize) {
          body(VectorLanes<scalar_t>{}, b, pixel);
        }
        for (; pixel < last; ++pixel) body(ScalarLanes<scalar_t>{}, b, pixel);
      }
    }
    stream_fence();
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
  scalar_t* ge;  // nullptr without ge inputs, like ge_index
  scalar_t* auto_mask;
  scalar_t* dynamic_mask;  // nullptr without pe_dynamic (the mask is all zeros)
  int64_t* pe_index;
  int64_t* ge_index;
  int32_t* route;
  //! The outputs the next op does not read (auto_mask, the indices, the route) are streamed.
  bool stream;
};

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

// With pe_dynamic and ge_rigid, ge_dynamic is given too (the ge term of the dynamic test).
template <typename scalar_t, bool kIdentity, bool kDynamic, bool kGe>
void auto_select_forward_kernel(const ErrorPointers& in, int64_t batch, int64_t sources, int64_t plane, scalar_t margin,
                                const SelectionOutputs<scalar_t>& outputs) {
  constexpr bool kGeDynamic = kDynamic && kGe;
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
      if (kDynamic) L::store(is_dynamic, dynamic_out + at);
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
    L::store(keep, auto_out + out, outputs.stream);
    L::store(keep * pe_min.value, pe_out + out);
    L::store_index(pe_min.source, outputs.pe_index + out, outputs.stream);
    const Value two = L::broadcast(scalar_t(2));
    const Value pe_key = two * pe_min.source + pe_min.dynamic;
    Value ge_key = zero;
    if (kGe) {
      L::store(keep * ge_min.value, ge_out + out);
      L::store_index(ge_min.source, outputs.ge_index + out, outputs.stream);
      ge_key = two * ge_min.source + ge_min.dynamic;
    }
    L::store_route(keep + two * pe_key, ge_key, outputs.route + out, outputs.stream);
  });
}

void auto_select_forward(const at::Tensor& pe_rigid, const at::Tensor& pe_identity, const at::Tensor& pe_dynamic,
                         const at::Tensor& ge_rigid, const at::Tensor& ge_dynamic, double eta, const at::Tensor& pe,
                         const at::Tensor& ge, const at::Tensor& auto_mask, const at::Tensor& dynamic_mask,
                         const at::Tensor& pe_index, const at::Tensor& ge_index, const at::Tensor& route) {
  const int64_t batch = pe_rigid.size(0), sources = pe_rigid.size(1);
  const int64_t plane = pe_rigid.size(2) * pe_rigid.size(3);
  const bool has_identity = pe_identity.defined(), has_dynamic = pe_dynamic.defined();
  const bool has_ge = ge_rigid.defined();
  AT_DISPATCH_FLOATING_TYPES(pe_rigid.scalar_type(), "asanet::auto_select", [&] {
    const ErrorPointers in{pe_rigid.data_ptr(), has_identity ? pe_identity.data_ptr() : nullptr,
                           has_dynamic ? pe_dynamic.data_ptr() : nullptr, has_ge ? ge_rigid.data_ptr() : nullptr,
                           has_dynamic && has_ge ? ge_dynamic.data_ptr() : nullptr};
    const SelectionOutputs<scalar_t> outputs{
        pe.mutable_data_ptr<scalar_t>(),
        has_ge ? ge.mutable_data_ptr<scalar_t>() : nullptr,
        auto_mask.mutable_data_ptr<scalar_t>(),
        has_dynamic ? dynamic_mask.mutable_data_ptr<scalar_t>() : nullptr,
        pe_index.mutable_data_ptr<int64_t>(),
        has_ge ? ge_index.mutable_data_ptr<int64_t>() : nullptr,
        route.mutable_data_ptr<int32_t>(),
        streams_output<scalar_t>((auto_mask.nbytes() + pe_index.nbytes() + ge_index.nbytes() + route.nbytes())),
    };
    const auto run = [&](auto identity, auto dynamic, auto with_ge) {
      auto_select_forward_kernel<scalar_t, decltype(identity)::value, decltype(dynamic)::value,
                                 decltype(with_ge)::value>(in, batch, sources, plane, static_cast<scalar_t>(eta),
                                                           outputs);
    };
    using Yes = std::true_type;
    using No = std::false_type;
    const auto with_identity = [&](auto identity) {
      if (has_dynamic && has_ge) return run(identity, Yes{}, Yes{});
      if (has_dynamic) return run(identity, Yes{}, No{});
      if (has_ge) return run(identity, No{}, Yes{});
      return run(identity, No{}, No{});
    };
    if (has_identity) {
      with_identity(Yes{});
    } else {
      with_identity(No{});
    }
  });
}

void auto_select_backward(const at::Tensor& grad_pe, const at::Tensor& grad_ge, const at::Tensor& route,
                          int64_t sources, const std::array<at::Tensor, 4>& grads) {
  const int64_t batch = route.size(0), plane = route.size(2) * route.size(3);
  const bool has_ge = grad_ge.defined();
  // A (B) gradient holds one value per batch element (numel B; for H = W = 1 both layouts agree).
  const bool pe_per_batch = grad_pe.numel() == batch, ge_per_batch = has_ge && grad_ge.numel() == batch;
  AT_DISPATCH_FLOATING_TYPES(grad_pe.scalar_type(), "asanet::auto_select_backward", [&] {
    const scalar_t* g_pe = grad_pe.const_data_ptr<scalar_t>();
    const scalar_t* g_ge = has_ge ? grad_ge.const_data_ptr<scalar_t>() : nullptr;
    const int32_t* routes = route.const_data_ptr<int32_t>();
    std::array<scalar_t*, 4> out{};
    for (int i = 0; i < 4; ++i) out[i] = grads[i].defined() ? grads[i].mutable_data_ptr<scalar_t>() : nullptr;

    // One pass routes both (B,1,H,W) gradients, times the auto-mask (keep * gradient, not a
    // select: a NaN gradient stays NaN where the auto-mask is 0, as in the reference), into the
    // rigid or dynamic entry of their selected source; every other entry gets exactly 0 (a
    // select, as torch.where and the min backward). The output pointers are the same for every
    // pixel, so their tests are perfectly predicted.
    for_each_pixel<scalar_t>(batch, plane, [&](auto lanes, int64_t b, int64_t pixel) {
      using L = decltype(lanes);
      using Value = typename L::Value;
      const Value zero = L::broadcast(scalar_t(0));
      const int64_t single = b * plane + pixel;
      Value keep, pe_key, ge_key;  // keys 2 s + d
      L::load_route(routes + single, keep, pe_key, ge_key);
      const Value pe_kept = (pe_per_batch ? L::broadcast(g_pe[b]) : L::load(g_pe + single)) * keep;
      const Value ge_kept = has_ge ? (ge_per_batch ? L::broadcast(g_ge[b]) : L::load(g_ge + single)) * keep : zero;
      for (int64_t s = 0; s < sources; ++s) {
        const int64_t at = (b * sources + s) * plane + pixel;
        const Value rigid_key = L::broadcast(static_cast<scalar_t>(2 * s));  // 2 s + 0
        const Value dynamic_key = L::broadcast(static_cast<scalar_t>(2 * s + 1));
        if (out[0]) L::store(L::select(L::equal(pe_key, rigid_key), pe_kept, zero), out[0] + at);
        if (out[1]) L::store(L::select(L::equal(pe_key, dynamic_key), pe_kept, zero), out[1] + at);
        if (out[2]) L::store(L::select(L::equal(ge_key, rigid_key), ge_kept, zero), out[2] + at);
        if (out[3]) L::store(L::select(L::equal(ge_key, dynamic_key), ge_kept, zero), out[3] + at);
      }
    });
  });
}

}  // namespace

AutoSelectKernels auto_select_kernels() { return {&auto_select_forward, &auto_select_backward}; }

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu
