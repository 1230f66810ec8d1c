// Bilinear taps of a row of sampling coordinates, shared by the forward and backward kernels of
// inverse_warp (docs/operators.md#inverse_warp). Include only from csrc/ops/cpu/vectorized/ units:
// the code lives in the CPU_CAPABILITY namespace so that the generic and the AVX2 copies stay
// apart.
//
// Every pixel takes the same vector path, whether its taps lie inside the image or not: each
// tap has a flat index clamped into the image (always safe to read) and a mask that is set only
// where the tap really lies inside and the sample is finite. Outside taps are selected away, not
// multiplied by 0, so a NaN or Inf elsewhere in the image cannot leak into them. No block of
// pixels leaves the vector path, however many of them sample near or beyond the border (under
// strong motion many do).
//
// Pixel centres sit at integer coordinates (align_corners=True): sampling at (u, v) = (3, 2)
// reads exactly src[2][3]. Out-of-image taps read 0; "border" first clamps the coordinate into
// [0, W-1] x [0, H-1] (its derivative is then 0, the borders themselves counting as outside, as
// in grid_sample). Non-finite coordinates are flagged so that callers write NaN instead of
// reading memory. The row loop is branch-free so that the compiler vectorises it.
#pragma once

#ifndef CPU_CAPABILITY
#error "bilinear.h is built per CPU capability: include it only from csrc/ops/cpu/vectorized/"
#endif

#include <ATen/cpu/vec/vec.h>

#include <algorithm>
#include <cstdint>
#include <type_traits>
#include <vector>

#include "common/aligned_buffer.h"

namespace asanet::cpu {
namespace CPU_CAPABILITY {

// Integer type of a tap index with the size of scalar_t (int32 for float, int64 for double), so
// that the indices load straight into the index vectors of at::vec::gather.
template <typename scalar_t>
using TapIndex = std::conditional_t<sizeof(scalar_t) == 4, int32_t, int64_t>;

// A plane padded by kTapPadBefore pixels before and kTapPadAfter after each row and column has
// a value for every tap of a saturated coordinate (x0 in [-2, size + 1], and x0 + 1).
constexpr int64_t kTapPadBefore = 2, kTapPadAfter = 3;

// Structure-of-arrays taps of one row, padded to whole vectors: the padding lanes keep the
// zeros they start with (tap (0, 0), not finite), so they read safely and contribute nothing.
template <typename scalar_t>
struct RowTaps {
  AlignedBuffer<TapIndex<scalar_t>> x0, y0;  // top-left tap (may lie outside the image)
  // The top-left tap's flat index in the padded plane, (y0 + 2) * (W + 5) + x0 + 2: one load a
  // lane for the kernels that address padded planes (the padding lanes' 0 is a padding value).
  AlignedBuffer<TapIndex<scalar_t>> padded_index;
  AlignedBuffer<scalar_t> wx1, wy1;   // weights of the right column / bottom row (others: 1 - w)
  AlignedBuffer<scalar_t> dx, dy;     // d(sampling coordinate)/d(u', v'): 0 where "border" clamped
  AlignedBuffer<scalar_t> finite;     // 1, or 0 for NaN/Inf coordinates: the sample is NaN

  static int64_t padded(int64_t width) {
    constexpr int64_t lanes = at::vec::Vectorized<scalar_t>::size();
    return (width + lanes - 1) / lanes * lanes;
  }
  explicit RowTaps(int64_t width)
      : x0(padded(width)), y0(padded(width)), padded_index(padded(width)), wx1(padded(width)), wy1(padded(width)),
        dx(padded(width)), dy(padded(width)), finite(padded(width)) {}
};

// Far-away coordinates are saturated to [-2, size + 1], where every tap is outside: the integer
// cast stays exact and the weights stay in [0, 1). Non-finite coordinates sample at 0 (flagged).
// Branch-free: value selects only.
template <bool kBorder, typename scalar_t>
void compute_row_taps(const scalar_t* __restrict u_src, const scalar_t* __restrict v_src, int64_t count,
                      int64_t width, int64_t height, RowTaps<scalar_t>& taps) {
  using Index = TapIndex<scalar_t>;
  Index* __restrict x0_out = taps.x0.data();
  Index* __restrict y0_out = taps.y0.data();
  Index* __restrict padded_out = taps.padded_index.data();
  scalar_t* __restrict wx_out = taps.wx1.data();
  scalar_t* __restrict wy_out = taps.wy1.data();
  scalar_t* __restrict dx_out = taps.dx.data();
  scalar_t* __restrict dy_out = taps.dy.data();
  scalar_t* __restrict finite_out = taps.finite.data();
  const scalar_t zero(0), one(1);
  const scalar_t high_x = static_cast<scalar_t>(width - 1), high_y = static_cast<scalar_t>(height - 1);
  const scalar_t low = kBorder ? zero : scalar_t(-2);
  const scalar_t limit_x = kBorder ? high_x : static_cast<scalar_t>(width + 1);
  const scalar_t limit_y = kBorder ? high_y : static_cast<scalar_t>(height + 1);
  // Whole vectors first (explicit: the compiler does not vectorise the float-to-int floor),
  // then the remainder one by one with the same arithmetic.
  using Vec = at::vec::Vectorized<scalar_t>;
  const Vec zeros(zero), ones(one), lows(low), limits_x(limit_x), limits_y(limit_y);
  const Vec highs_x(high_x), highs_y(high_y);
  using IndexVec = at::vec::Vectorized<Index>;
  const Index pad = static_cast<Index>(kTapPadBefore);
  const Index padded_width = static_cast<Index>(width + kTapPadBefore + kTapPadAfter);
  const IndexVec pads(pad), padded_widths(padded_width);
  int64_t start = 0;
  for (; start + Vec::size() <= count; start += Vec::size()) {
    const Vec u = Vec::loadu(u_src + start), v = Vec::loadu(v_src + start);
    const Vec finite_mask = ((u - u) == zeros) & ((v - v) == zeros);  // all bits set where finite
    const Vec safe_u = Vec::blendv(zeros, u, finite_mask), safe_v = Vec::blendv(zeros, v, finite_mask);
    const Vec dx = kBorder ? (safe_u > zeros) & (safe_u < highs_x) & ones : ones;
    const Vec dy = kBorder ? (safe_v > zeros) & (safe_v < highs_y) & ones : ones;
    const Vec x = at::vec::minimum(at::vec::maximum(safe_u, lows), limits_x);
    const Vec y = at::vec::minimum(at::vec::maximum(safe_v, lows), limits_y);
    const Vec x_floor = x.floor(), y_floor = y.floor();
    const IndexVec x0 = at::vec::convert_to_int_of_same_size(x_floor);
    const IndexVec y0 = at::vec::convert_to_int_of_same_size(y_floor);
    x0.store(x0_out + start);
    y0.store(y0_out + start);
    ((y0 + pads) * padded_widths + x0 + pads).store(padded_out + start);
    (x - x_floor).store(wx_out + start);
    (y - y_floor).store(wy_out + start);
    dx.store(dx_out + start);
    dy.store(dy_out + start);
    (finite_mask & ones).store(finite_out + start);
  }
  const int32_t length = static_cast<int32_t>(count);
  for (int32_t i = static_cast<int32_t>(start); i < length; ++i) {
    const scalar_t u = u_src[i], v = v_src[i];
    // x - x is 0 for finite x, NaN for NaN and Inf.
    const bool is_finite = (u - u == zero) & (v - v == zero);
    const scalar_t safe_u = is_finite ? u : zero, safe_v = is_finite ? v : zero;
    // "border": the clamp's derivative is 0 outside and on the borders (as in grid_sample).
    dx_out[i] = kBorder ? (safe_u > zero ? one : zero) * (safe_u < high_x ? one : zero) : one;
    dy_out[i] = kBorder ? (safe_v > zero ? one : zero) * (safe_v < high_y ? one : zero) : one;
    const scalar_t x = std::min(std::max(safe_u, low), limit_x);
    const scalar_t y = std::min(std::max(safe_v, low), limit_y);
    const Index x_truncated = static_cast<Index>(x), y_truncated = static_cast<Index>(y);
    const Index x0 = x_truncated - (x < static_cast<scalar_t>(x_truncated) ? 1 : 0);  // floor
    const Index y0 = y_truncated - (y < static_cast<scalar_t>(y_truncated) ? 1 : 0);
    x0_out[i] = x0;
    y0_out[i] = y0;
    padded_out[i] = (y0 + pad) * padded_width + x0 + pad;
    wx_out[i] = x - static_cast<scalar_t>(x0);
    wy_out[i] = y - static_cast<scalar_t>(y0);
    finite_out[i] = is_finite ? one : zero;
  }
}

template <typename scalar_t>
void compute_row_taps(const scalar_t* u_src, const scalar_t* v_src, int64_t count, int64_t width, int64_t height,
                      bool border, RowTaps<scalar_t>& taps) {
  if (border) {
    compute_row_taps<true>(u_src, v_src, count, width, height, taps);
  } else {
    compute_row_taps<false>(u_src, v_src, count, width, height, taps);
  }
}

// The bilinear weights of Vectorized::size() consecutive pixels of a row, starting at pixel u:
// weight[k] of tap k = (y0 + k / 2, x0 + k % 2), i.e. 00, 01, 10, 11.
template <typename scalar_t>
struct VectorWeights {
  using Vec = at::vec::Vectorized<scalar_t>;

  Vec weight[4];
  Vec wx, wy;    // weights of the right column / bottom row
  Vec finite;    // mask: the sampling coordinate is finite

  __attribute__((always_inline)) VectorWeights(const RowTaps<scalar_t>& taps, int64_t u) {
    finite = Vec::loadu(&taps.finite[u]) != Vec(scalar_t(0));
    wx = Vec::loadu(&taps.wx1[u]);
    wy = Vec::loadu(&taps.wy1[u]);
    const Vec unit(scalar_t(1));
    const Vec column_weight[2] = {unit - wx, wx}, row_weight[2] = {unit - wy, wy};
    for (int r = 0; r < 2; ++r) {
      for (int c = 0; c < 2; ++c) weight[2 * r + c] = column_weight[c] * row_weight[r];
    }
  }
};

// The four taps of the same pixels for reading a planar image: flat indices clamped into the
// image plane, and masks (all bits set) of the taps inside the image for finite samples.
template <typename scalar_t>
struct VectorTaps : VectorWeights<scalar_t> {
  using Vec = at::vec::Vectorized<scalar_t>;
  using IndexVec = at::vec::Vectorized<TapIndex<scalar_t>>;
  static_assert(Vec::size() == IndexVec::size(), "one index lane per value lane");

  IndexVec index[4];
  Vec inside[4];

  __attribute__((always_inline)) VectorTaps(const RowTaps<scalar_t>& taps, int64_t u, int64_t width, int64_t height)
      : VectorWeights<scalar_t>(taps, u) {
    using Index = TapIndex<scalar_t>;
    const IndexVec zero(Index(0)), one(Index(1)), stride(static_cast<Index>(width));
    const IndexVec last_x(static_cast<Index>(width - 1)), last_y(static_cast<Index>(height - 1));
    const IndexVec x0 = IndexVec::loadu(&taps.x0[u]), y0 = IndexVec::loadu(&taps.y0[u]);
    const IndexVec xs[2] = {x0, x0 + one}, ys[2] = {y0, y0 + one};
    for (int r = 0; r < 2; ++r) {
      const IndexVec row_inside = (ys[r] >= zero) & (ys[r] <= last_y);
      const IndexVec row_start = at::vec::minimum(at::vec::maximum(ys[r], zero), last_y) * stride;
      for (int c = 0; c < 2; ++c) {
        const IndexVec column_inside = (xs[c] >= zero) & (xs[c] <= last_x);
        index[2 * r + c] = row_start + at::vec::minimum(at::vec::maximum(xs[c], zero), last_x);
        inside[2 * r + c] = at::vec::cast<scalar_t>(row_inside & column_inside) & this->finite;
      }
    }
  }

  //! Tap k of one channel plane: its value inside the image, 0 outside.
  Vec sample(const scalar_t* channel, int k) const {
    return Vec::blendv(Vec(scalar_t(0)), at::vec::gather<sizeof(scalar_t)>(channel, index[k]), inside[k]);
  }
};

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu
