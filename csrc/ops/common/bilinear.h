// Bilinear taps shared by the forward and backward kernels of inverse_warp (SPEC §3.1).
//
// Pixel centres sit at integer coordinates (align_corners=True): sampling at (u, v) = (3, 2)
// reads exactly src[2][3]. Out-of-image taps read 0; "border" first clamps the coordinate into
// [0, W-1] x [0, H-1] (its derivative is then 0, the borders themselves counting as outside,
// as in grid_sample). Non-finite coordinates give no taps and are flagged so that callers
// write NaN instead of reading memory.
#pragma once

#include <cmath>
#include <cstdint>

namespace asanet {

template <typename scalar_t>
struct BilinearTaps {
  int64_t x0;           // left column of the 2x2 neighbourhood (may lie outside the image)
  int64_t y0;           // top row
  scalar_t wx1;         // weight of the right column; the left one has 1 - wx1
  scalar_t wy1;         // weight of the bottom row; the top one has 1 - wy1
  scalar_t dx_dcoord;   // d(sampling x)/d(u'): 0 where "border" clamped, else 1
  scalar_t dy_dcoord;   // d(sampling y)/d(v')
  bool finite;          // false for NaN/Inf coordinates: the sample is NaN
};

inline bool inside(int64_t index, int64_t size) { return index >= 0 && index < size; }

// Clamps the coordinate for "border" padding and reports the derivative of the clamp.
template <typename scalar_t>
inline scalar_t clamp_to_border(scalar_t coord, int64_t size, scalar_t* derivative) {
  const scalar_t high = static_cast<scalar_t>(size - 1);
  if (coord <= scalar_t(0)) {
    *derivative = scalar_t(0);
    return scalar_t(0);
  }
  if (coord >= high) {
    *derivative = scalar_t(0);
    return high;
  }
  *derivative = scalar_t(1);
  return coord;
}

// Integer floor of a finite coordinate, saturated to [-2, size + 1] so that far-away points
// never overflow the cast; every saturated tap is outside the image anyway.
template <typename scalar_t>
inline int64_t saturated_floor(scalar_t coord, int64_t size) {
  if (coord < scalar_t(-2)) return -2;
  if (coord >= static_cast<scalar_t>(size + 1)) return size + 1;
  const int64_t truncated = static_cast<int64_t>(coord);  // in range: the cast is exact
  return truncated - (coord < static_cast<scalar_t>(truncated) ? 1 : 0);
}

template <typename scalar_t>
inline BilinearTaps<scalar_t> bilinear_taps(scalar_t u, scalar_t v, int64_t width, int64_t height,
                                            bool border) {
  BilinearTaps<scalar_t> taps;
  taps.finite = std::isfinite(u) && std::isfinite(v);
  if (!taps.finite) {
    taps.x0 = taps.y0 = -2;
    taps.wx1 = taps.wy1 = scalar_t(0);
    taps.dx_dcoord = taps.dy_dcoord = scalar_t(0);
    return taps;
  }
  scalar_t x = u, y = v;
  taps.dx_dcoord = taps.dy_dcoord = scalar_t(1);
  if (border) {
    x = clamp_to_border(u, width, &taps.dx_dcoord);
    y = clamp_to_border(v, height, &taps.dy_dcoord);
  }
  taps.x0 = saturated_floor(x, width);
  taps.y0 = saturated_floor(y, height);
  taps.wx1 = x - static_cast<scalar_t>(taps.x0);
  taps.wy1 = y - static_cast<scalar_t>(taps.y0);
  // A column (row) pair entirely outside the image contributes nothing: zero its weight so
  // that far-away (saturated) coordinates never produce huge weights.
  if (!inside(taps.x0, width) && !inside(taps.x0 + 1, width)) taps.wx1 = scalar_t(0);
  if (!inside(taps.y0, height) && !inside(taps.y0 + 1, height)) taps.wy1 = scalar_t(0);
  return taps;
}

}  // namespace asanet
