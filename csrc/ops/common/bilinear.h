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

#include <cstdint>
#include <vector>

namespace asanet::cpu {
namespace CPU_CAPABILITY {

template <typename scalar_t>
struct RowTaps {
  std::vector<int32_t> x0, y0;      // top-left tap (may lie outside the image)
  std::vector<scalar_t> wx1, wy1;   // weights of the right column / bottom row (others: 1 - w)
  std::vector<scalar_t> dx, dy;     // d(sampling coordinate)/d(u', v'): 0 where "border" clamped
  std::vector<uint8_t> finite;      // 0 for NaN/Inf coordinates: the sample is NaN

  explicit RowTaps(int64_t width) : x0(width), y0(width), wx1(width), wy1(width), dx(width), dy(width), finite(width) {}
};

// Coordinate actually sampled along one axis of `size` pixels, and its derivative. Far-away
// coordinates are saturated to [-2, size + 1], where every tap is outside: the integer cast stays
// exact and the weights stay in [0, 1).
template <typename scalar_t>
inline scalar_t sampling_coordinate(scalar_t coord, bool is_finite, int64_t size, bool border, scalar_t* derivative) {
  const scalar_t high = static_cast<scalar_t>(size - 1);
  const scalar_t safe = is_finite ? coord : scalar_t(0);
  if (border) {
    *derivative = (safe > scalar_t(0) && safe < high) ? scalar_t(1) : scalar_t(0);
    return safe < scalar_t(0) ? scalar_t(0) : (safe > high ? high : safe);
  }
  *derivative = scalar_t(1);
  const scalar_t low_limit = scalar_t(-2), high_limit = static_cast<scalar_t>(size + 1);
  return safe < low_limit ? low_limit : (safe > high_limit ? high_limit : safe);
}

template <typename scalar_t>
void compute_row_taps(const scalar_t* u_src, const scalar_t* v_src, int64_t count, int64_t width, int64_t height,
                      bool border, RowTaps<scalar_t>& taps) {
  for (int64_t i = 0; i < count; ++i) {
    // x - x is 0 for finite x, NaN for NaN and Inf.
    const bool is_finite = (u_src[i] - u_src[i] == scalar_t(0)) & (v_src[i] - v_src[i] == scalar_t(0));
    const scalar_t x = sampling_coordinate(u_src[i], is_finite, width, border, &taps.dx[i]);
    const scalar_t y = sampling_coordinate(v_src[i], is_finite, height, border, &taps.dy[i]);
    const int32_t x_truncated = static_cast<int32_t>(x), y_truncated = static_cast<int32_t>(y);
    const int32_t x0 = x_truncated - (x < static_cast<scalar_t>(x_truncated) ? 1 : 0);  // floor
    const int32_t y0 = y_truncated - (y < static_cast<scalar_t>(y_truncated) ? 1 : 0);
    taps.x0[i] = x0;
    taps.y0[i] = y0;
    taps.wx1[i] = x - static_cast<scalar_t>(x0);
    taps.wy1[i] = y - static_cast<scalar_t>(y0);
    taps.finite[i] = static_cast<uint8_t>(is_finite);
  }
}

inline bool inside(int64_t index, int64_t size) { return static_cast<uint64_t>(index) < static_cast<uint64_t>(size); }

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu
