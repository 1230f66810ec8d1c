// Bilinear taps of a row of sampling coordinates, shared by the forward and backward kernels of
// inverse_warp (SPEC §3.1). Include only from csrc/ops/cpu/vectorized/ units: the code lives in
// the CPU_CAPABILITY namespace so that the generic and the AVX2 copies stay apart.
//
// Pixel centres sit at integer coordinates (align_corners=True): sampling at (u, v) = (3, 2)
// reads exactly src[2][3]. Out-of-image taps read 0; "border" first clamps the coordinate into
// [0, W-1] x [0, H-1] (its derivative is then 0, the borders themselves counting as outside, as
// in grid_sample). Non-finite coordinates are flagged so that callers write NaN instead of
// reading memory. The row loop is branch-free so that the compiler vectorises it.
#pragma once

#include <algorithm>
#include <cstdint>
#include <type_traits>
#include <vector>

namespace asanet::cpu {
namespace CPU_CAPABILITY {

// Integer type of a tap index with the size of scalar_t (int32 for float, int64 for double), so
// that the indices load straight into the index vectors of at::vec::gather.
template <typename scalar_t>
using TapIndex = std::conditional_t<sizeof(scalar_t) == 4, int32_t, int64_t>;

template <typename scalar_t>
struct RowTaps {
  std::vector<TapIndex<scalar_t>> x0, y0;  // top-left tap (may lie outside the image)
  std::vector<scalar_t> wx1, wy1;   // weights of the right column / bottom row (others: 1 - w)
  std::vector<scalar_t> dx, dy;     // d(sampling coordinate)/d(u', v'): 0 where "border" clamped
  std::vector<uint8_t> finite;      // 0 for NaN/Inf coordinates: the sample is NaN

  explicit RowTaps(int64_t width) : x0(width), y0(width), wx1(width), wy1(width), dx(width), dy(width), finite(width) {}
};

// Coordinate actually sampled along one axis of `size` pixels, and its derivative. Far-away
// coordinates are saturated to [-2, size + 1], where every tap is outside: the integer cast stays
// exact and the weights stay in [0, 1). Non-finite coordinates sample at 0 (flagged by the caller).
template <bool kBorder, typename scalar_t>
inline scalar_t sampling_coordinate(scalar_t coord, bool is_finite, int64_t size, scalar_t* derivative) {
  const scalar_t high = static_cast<scalar_t>(size - 1);
  const scalar_t safe = is_finite ? coord : scalar_t(0);
  if (kBorder) {
    *derivative = static_cast<scalar_t>((safe > scalar_t(0)) & (safe < high));
    return std::min(std::max(safe, scalar_t(0)), high);
  }
  *derivative = scalar_t(1);
  return std::min(std::max(safe, scalar_t(-2)), static_cast<scalar_t>(size + 1));
}

template <bool kBorder, typename scalar_t>
void compute_row_taps(const scalar_t* u_src, const scalar_t* v_src, int64_t count, int64_t width, int64_t height,
                      RowTaps<scalar_t>& taps) {
  using Index = TapIndex<scalar_t>;
  Index* __restrict x0_out = taps.x0.data();
  Index* __restrict y0_out = taps.y0.data();
  scalar_t* __restrict wx_out = taps.wx1.data();
  scalar_t* __restrict wy_out = taps.wy1.data();
  scalar_t* __restrict dx_out = taps.dx.data();
  scalar_t* __restrict dy_out = taps.dy.data();
  uint8_t* __restrict finite_out = taps.finite.data();
  const int32_t length = static_cast<int32_t>(count);  // an int32 counter lets the loop vectorise
  for (int32_t i = 0; i < length; ++i) {
    // x - x is 0 for finite x, NaN for NaN and Inf.
    const bool is_finite = (u_src[i] - u_src[i] == scalar_t(0)) & (v_src[i] - v_src[i] == scalar_t(0));
    const scalar_t x = sampling_coordinate<kBorder>(u_src[i], is_finite, width, &dx_out[i]);
    const scalar_t y = sampling_coordinate<kBorder>(v_src[i], is_finite, height, &dy_out[i]);
    const Index x_truncated = static_cast<Index>(x), y_truncated = static_cast<Index>(y);
    const Index x0 = x_truncated - static_cast<Index>(x < static_cast<scalar_t>(x_truncated));  // floor
    const Index y0 = y_truncated - static_cast<Index>(y < static_cast<scalar_t>(y_truncated));
    x0_out[i] = x0;
    y0_out[i] = y0;
    wx_out[i] = x - static_cast<scalar_t>(x0);
    wy_out[i] = y - static_cast<scalar_t>(y0);
    finite_out[i] = static_cast<uint8_t>(is_finite);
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

inline bool inside(int64_t index, int64_t size) { return static_cast<uint64_t>(index) < static_cast<uint64_t>(size); }

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu
