// The AVX-512 register paths of the SSIM window. common/ssim_window.h includes this file in the
// AVX-512 build only, after the generic code it builds on (reflect_index, the SSIM terms and
// coefficients):
//   - clamp_unit_interval, where_in_unit_interval and sign_of for Vectorized<float> and
//     Vectorized<double>, with comparisons into mask registers used directly, where
//     Vectorized's blendv and comparison operators turn every mask into a vector and back;
//   - rows_in_registers: the rows that take the register loops (float rows of whole vectors);
//   - for_each_window_in_registers: the forward's window loop with the column sums in registers;
//   - adjoint_window_row_in_registers: the backward's window row and its horizontal adjoint,
//     likewise.
#pragma once

#if !defined(CPU_CAPABILITY_AVX512)
#error "ssim_window_avx512.h holds AVX-512 code: include it only through common/ssim_window.h"
#endif

#include <ATen/cpu/vec/vec.h>
#include <immintrin.h>

#include <algorithm>
#include <cstdint>
#include <type_traits>

namespace asanet::cpu {
namespace CPU_CAPABILITY {

// AVX-512 forms of clamp_unit_interval, where_in_unit_interval and sign_of (common/ssim_window.h):
// comparisons into mask registers used directly, where Vectorized's blendv and comparison
// operators turn every mask into a vector and back. max_ps(a, b) returns b when either is NaN, so
// max(0, v) then min(1, .) keeps a NaN v, as the blends do; -0 stays -0 (it is neither below 0
// nor above 1).
template <>
inline at::vec::Vectorized<float> clamp_unit_interval(const at::vec::Vectorized<float>& value) {
  return _mm512_min_ps(_mm512_set1_ps(1.0f), _mm512_max_ps(_mm512_setzero_ps(), value));
}
template <>
inline at::vec::Vectorized<double> clamp_unit_interval(const at::vec::Vectorized<double>& value) {
  return _mm512_min_pd(_mm512_set1_pd(1.0), _mm512_max_pd(_mm512_setzero_pd(), value));
}

template <>
inline at::vec::Vectorized<float> where_in_unit_interval(const at::vec::Vectorized<float>& value,
                                                         const at::vec::Vectorized<float>& gradient) {
  const __mmask16 inside = _mm512_cmp_ps_mask(value, _mm512_setzero_ps(), _CMP_GE_OQ) &
                           _mm512_cmp_ps_mask(value, _mm512_set1_ps(1.0f), _CMP_LE_OQ);
  return _mm512_maskz_mov_ps(inside, gradient);
}
template <>
inline at::vec::Vectorized<double> where_in_unit_interval(const at::vec::Vectorized<double>& value,
                                                          const at::vec::Vectorized<double>& gradient) {
  const __mmask8 inside = _mm512_cmp_pd_mask(value, _mm512_setzero_pd(), _CMP_GE_OQ) &
                          _mm512_cmp_pd_mask(value, _mm512_set1_pd(1.0), _CMP_LE_OQ);
  return _mm512_maskz_mov_pd(inside, gradient);
}

template <>
inline at::vec::Vectorized<float> sign_of(const at::vec::Vectorized<float>& value) {
  const __m512 zero = _mm512_setzero_ps(), one = _mm512_set1_ps(1.0f);
  return _mm512_sub_ps(_mm512_maskz_mov_ps(_mm512_cmp_ps_mask(value, zero, _CMP_GT_OQ), one),
                       _mm512_maskz_mov_ps(_mm512_cmp_ps_mask(value, zero, _CMP_LT_OQ), one));
}
template <>
inline at::vec::Vectorized<double> sign_of(const at::vec::Vectorized<double>& value) {
  const __m512d zero = _mm512_setzero_pd(), one = _mm512_set1_pd(1.0);
  return _mm512_sub_pd(_mm512_maskz_mov_pd(_mm512_cmp_pd_mask(value, zero, _CMP_GT_OQ), one),
                       _mm512_maskz_mov_pd(_mm512_cmp_pd_mask(value, zero, _CMP_LT_OQ), one));
}

//! Whether rows `width` long of S run the window loops with the column sums in registers
//! (for_each_window_in_registers, adjoint_window_row_in_registers): float rows of a whole number
//! of AVX-512 vectors, at least two.
template <typename S>
inline bool rows_in_registers(int64_t width) {
  return std::is_same_v<S, float> && width % 16 == 0 && width >= 32;
}

//! One AVX-512 vector of floats: 16 columns.
using Vec16 = at::vec::Vectorized<float>;

//! Every lane of `v` set to its lane `lane`.
inline Vec16 broadcast_lane(const Vec16& v, int lane) { return _mm512_permutexvar_ps(_mm512_set1_epi32(lane), v); }
//! [before[15], current[0 .. 14]]: lane k holds the column left of lane k's.
inline Vec16 shifted_right(const Vec16& before, const Vec16& current) {
  return _mm512_castsi512_ps(_mm512_alignr_epi32(_mm512_castps_si512(current), _mm512_castps_si512(before), 15));
}
//! [current[1 .. 15], after[0]]: lane k holds the column right of lane k's.
inline Vec16 shifted_left(const Vec16& current, const Vec16& after) {
  return _mm512_castsi512_ps(_mm512_alignr_epi32(_mm512_castps_si512(after), _mm512_castps_si512(current), 1));
}

//! The whole-row window loop of column_sums + for_each_window with the column sums kept in
//! registers: instead of writing the five column-sum rows to scratch and reading each back at
//! j-1, j and j+1 (two of the three loads spanning two cache lines), each vector of column sums
//! is computed once from aligned loads and its neighbours' lanes are shifted in from the vectors
//! before and after it (valignd), so each input row is read once, from aligned loads that stay
//! within a cache line (timings: docs/performance.md, kernel memory layout). The sums are added
//! in the same order as there, and the reflected border columns read the same values ((s[1] + s[0]) + s[1]
//! at column 0); the compiler fuses the products into multiply-adds in its own way in each
//! loop, so results agree with the scratch loop's to rounding (1 ulp), not bit for bit.
//! Calls fn(j, sum_x, sum_y, sum_xx, sum_yy, sum_xy) for j = 0, 16, ..., width - 16 in order.
template <typename Fn>
inline void for_each_window_in_registers(const float* x, const float* y, int64_t height, int64_t width, int64_t row,
                                         Fn&& fn) {
  using Vec = Vec16;
  const int64_t up = reflect_index(row - 1, height) * width;
  const int64_t centre = row * width;
  const int64_t down = reflect_index(row + 1, height) * width;
  // The input row that the next output row's window adds (row + 2) is fetched into the cache a
  // row ahead, a vector to the right of the columns read here (a software prefetch), so that
  // row is in the cache when the next output row reads it. Values are unchanged.
  const int64_t next_new_row = row + 2 < height ? (row + 2) * width : -1;
  // The five column sums of the 16 columns at j (the arithmetic of column_sums).
  auto column = [&](int64_t j, Vec (&out)[5]) {
    if (next_new_row >= 0) {
      const int64_t ahead = next_new_row + std::min<int64_t>(j + 16, width - 16);
      __builtin_prefetch(x + ahead);
      __builtin_prefetch(y + ahead);
    }
    const Vec x0 = Vec::loadu(x + up + j), x1 = Vec::loadu(x + centre + j), x2 = Vec::loadu(x + down + j);
    const Vec y0 = Vec::loadu(y + up + j), y1 = Vec::loadu(y + centre + j), y2 = Vec::loadu(y + down + j);
    out[0] = (x0 + x1) + x2;
    out[1] = (y0 + y1) + y2;
    out[2] = (x0 * x0 + x1 * x1) + x2 * x2;
    out[3] = (y0 * y0 + y1 * y1) + y2 * y2;
    out[4] = (x0 * y0 + x1 * y1) + x2 * y2;
  };
  Vec before[5], current[5], after[5];
  column(0, current);
  for (int m = 0; m < 5; ++m) before[m] = broadcast_lane(current[m], 1);  // column -1 reflects to 1
  for (int64_t j = 0; j < width; j += 16) {
    if (j + 16 < width) {
      column(j + 16, after);
    } else {
      for (int m = 0; m < 5; ++m) after[m] = broadcast_lane(current[m], 14);  // column W reflects to W-2
    }
    Vec sums[5];
    for (int m = 0; m < 5; ++m) {
      sums[m] = (shifted_right(before[m], current[m]) + current[m]) + shifted_left(current[m], after[m]);
    }
    fn(j, sums[0], sums[1], sums[2], sums[3], sums[4]);
    for (int m = 0; m < 5; ++m) {
      before[m] = current[m];
      current[m] = after[m];
    }
  }
}

//! adjoint_row at the 16 columns from j, in registers: `current` holds the per-window values
//! there, `before` / `after` the 16 before and after. `first` / `last`: the row's first / last
//! 16 columns, where the border weights apply (column 0 has no left term and column 1 reads
//! g[0] twice; column W-2 reads g[W-1] twice and column W-1 has no right term), added in
//! adjoint_row's order (left + centre) + right.
inline Vec16 adjoint_chunk(const Vec16& before, const Vec16& current, const Vec16& after, bool first, bool last) {
  Vec16 left = shifted_right(before, current), right = shifted_left(current, after);
  Vec16 value;
  if (first) {
    left = _mm512_mask_add_ps(left, 0x0002, left, left);
    value = _mm512_mask_add_ps(current, 0xFFFE, left, current);
  } else {
    value = left + current;
  }
  if (last) {
    right = _mm512_mask_add_ps(right, 0x4000, right, right);
    return _mm512_mask_add_ps(value, 0x7FFF, value, right);
  }
  return value + right;
}

//! The backward's window row `row` in registers (rows_in_registers): the SSIM partials of each
//! window (weight_of(row, j, ssim) the incoming gradient / 9) and their horizontal adjoint,
//! stored into out[m] for the coefficients m that are `needed` (d_mean_x, d_mean_y, d_square,
//! d_cross), with no scratch rows between. The column sums, the coefficients and the adjoint
//! are those of the scratch loops (column_sums, for_each_window, adjoint_row), to rounding.
template <typename WeightOf>
inline void adjoint_window_row_in_registers(const float* x, const float* y, int64_t height, int64_t width,
                                            int64_t row, const bool (&needed)[4], WeightOf& weight_of,
                                            float* const (&out)[4]) {
  const Vec16 zero(0.0f);
  Vec16 before[4] = {zero, zero, zero, zero}, current[4] = {zero, zero, zero, zero};
  // The adjoint of the 16 columns from j, once the coefficients of the 16 after them are known.
  auto adjoin = [&](int64_t j, const Vec16 (&after)[4], bool first, bool last) {
    for (int m = 0; m < 4; ++m) {
      if (needed[m]) adjoint_chunk(before[m], current[m], after[m], first, last).store(out[m] + j);
    }
  };
  for_each_window_in_registers(x, y, height, width, row, [&](int64_t j, Vec16 sum_x, Vec16 sum_y, Vec16 sum_xx,
                                                             Vec16 sum_yy, Vec16 sum_xy) {
    const SsimTerms<Vec16> terms = ssim_terms(sum_x, sum_y, sum_xx, sum_yy, sum_xy);
    const SsimCoefficients<Vec16> c = ssim_coefficients(terms, Vec16(weight_of(row, j, ssim_value(terms))));
    const Vec16 coefficients[4] = {c.d_mean_x, c.d_mean_y, c.d_square, c.d_cross};
    if (j > 0) adjoin(j - 16, coefficients, j == 16, false);
    for (int m = 0; m < 4; ++m) {
      before[m] = current[m];
      current[m] = coefficients[m];
    }
  });
  adjoin(width - 16, current, false, true);  // `after` only reaches the masked-out last lane
}

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu
