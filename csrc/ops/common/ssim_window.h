// The 3x3 SSIM window (docs/operators.md#ssim) and its adjoint, row by row, shared by the SSIM and
// the photometric-error kernels (csrc/ops/cpu/vectorized/ssim_kernels.cpp).
//
// Forward: the five window moments of a pixel are 3x3 box sums, with reflection padding of 1
// (torch's "reflect": index -1 reads 1, index n reads n-2), of x, y, x^2, y^2 and x*y. They are
// computed as a vertical 3-row sum (column_sums) followed by a horizontal 3-tap sum
// (for_each_window), so every output row depends only on three input rows and any split of
// the rows between threads gives bitwise the same result.
//
// Backward (gather formulation, no scatter, no atomics): the transpose of "reflect-pad then sum
// 3 taps" along one axis of length n maps a per-window gradient g to
//     adjoint[i] = w_left(i) * g[i-1] + g[i] + w_right(i) * g[i+1],
// with w_left(i) = 0 for i = 0, 2 for i = 1 (window 0 reads pixel 1 twice), else 1, and
// w_right(i) = 0 for i = n-1, 2 for i = n-2, else 1. Each input pixel thus sums the
// contributions of its own 3x3 output neighbourhood in a fixed order.
//
// The code is compiled once per CPU capability (generic and AVX2 translation units), so it lives
// in the inline namespace CPU_CAPABILITY, as ATen's own kernels do.
#pragma once

#ifndef CPU_CAPABILITY
#error "ssim_window.h is built per CPU capability: include it only from csrc/ops/cpu/vectorized/"
#endif

#include <ATen/cpu/vec/vec.h>

#if defined(CPU_CAPABILITY_AVX512)
#include <immintrin.h>
#endif

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <type_traits>

namespace asanet::ssim_window {
inline namespace CPU_CAPABILITY {

//! SSIM stabilisers for images in [0, 1] (docs/operators.md#ssim): C1 = 0.01^2, C2 = 0.03^2.
constexpr double kC1 = 0.01 * 0.01;
constexpr double kC2 = 0.03 * 0.03;

//! torch's reflection padding of 1: -1 -> 1 and n -> n-2 (needs n >= 2).
constexpr int64_t reflect_index(int64_t index, int64_t size) {
  return index < 0 ? -index : (index >= size ? 2 * size - 2 - index : index);
}

// ---------------------------------------------------------------------------------------------
// Scalar / vector uniformity: the window formulas are written once as templates over T, which
// is either the scalar type (image borders, rows shorter than a vector) or at::vec::Vectorized
// of it (everywhere else).
// ---------------------------------------------------------------------------------------------
template <typename T>
struct ScalarOf {
  using type = T;
};
template <typename S>
struct ScalarOf<at::vec::Vectorized<S>> {
  using type = S;
};

//! Type tag: for_each_column calls its body with Lane<Vectorized<S>> and Lane<S>.
template <typename T>
struct Lane {
  using type = T;
};

template <typename T, typename S>
inline T load(const S* pointer) {
  if constexpr (std::is_same_v<T, S>) {
    return *pointer;
  } else {
    return T::loadu(pointer);
  }
}

template <typename S>
inline void store(S* pointer, S value) {
  *pointer = value;
}
template <typename S>
inline void store(S* pointer, const at::vec::Vectorized<S>& value) {
  value.store(pointer);
}

//! clamp(v, 0, 1) that keeps NaN (as torch.clamp does): comparisons with NaN are false.
template <typename S>
inline S clamp_unit_interval(S value) {
  return value < S(0) ? S(0) : (value > S(1) ? S(1) : value);
}
template <typename S>
inline at::vec::Vectorized<S> clamp_unit_interval(const at::vec::Vectorized<S>& value) {
  using Vec = at::vec::Vectorized<S>;
  const Vec zero(S(0)), one(S(1));
  Vec result = Vec::blendv(value, zero, value < zero);
  return Vec::blendv(result, one, value > one);
}
#if defined(CPU_CAPABILITY_AVX512)
// AVX-512 forms of these helpers: comparisons into mask registers used directly, where
// Vectorized's blendv and comparison operators turn every mask into a vector and back.
// max_ps(a, b) returns b when either is NaN, so max(0, v) then min(1, .) keeps a NaN v, as the
// blends do; -0 stays -0 (it is neither below 0 nor above 1).
template <>
inline at::vec::Vectorized<float> clamp_unit_interval(const at::vec::Vectorized<float>& value) {
  return _mm512_min_ps(_mm512_set1_ps(1.0f), _mm512_max_ps(_mm512_setzero_ps(), value));
}
template <>
inline at::vec::Vectorized<double> clamp_unit_interval(const at::vec::Vectorized<double>& value) {
  return _mm512_min_pd(_mm512_set1_pd(1.0), _mm512_max_pd(_mm512_setzero_pd(), value));
}
#endif

//! torch's clamp(v, 0, 1) backward: passes `gradient` where 0 <= v <= 1 (inclusive), else 0.
template <typename S>
inline S where_in_unit_interval(S value, S gradient) {
  return (value >= S(0) && value <= S(1)) ? gradient : S(0);
}
template <typename S>
inline at::vec::Vectorized<S> where_in_unit_interval(const at::vec::Vectorized<S>& value,
                                                     const at::vec::Vectorized<S>& gradient) {
  using Vec = at::vec::Vectorized<S>;
  const Vec zero(S(0)), one(S(1));
  return Vec::blendv(zero, gradient, (value >= zero) & (value <= one));
}
#if defined(CPU_CAPABILITY_AVX512)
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
#endif

//! sign(d) with sign(0) = 0 and sign(NaN) = 0: torch's gradient of |d|.
template <typename S>
inline S sign_of(S value) {
  return S(value > S(0)) - S(value < S(0));
}
template <typename S>
inline at::vec::Vectorized<S> sign_of(const at::vec::Vectorized<S>& value) {
  const at::vec::Vectorized<S> zero(S(0));
  return value.gt(zero) - value.lt(zero);
}
#if defined(CPU_CAPABILITY_AVX512)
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
#endif

template <typename S>
inline S absolute(S value) {
  return std::abs(value);
}
template <typename S>
inline at::vec::Vectorized<S> absolute(const at::vec::Vectorized<S>& value) {
  return value.abs();
}

//! Calls body(j, Lane<Vectorized<S>>{}) for vector chunks that cover [begin, end), or, for a
//! range shorter than one vector, body(j, Lane<S>{}) column by column. Where the range is not a
//! whole number of vectors the last chunk ends at `end` and overlaps the one before it: the
//! bodies store values computed from their inputs alone (none reads back what it stores), so a
//! column computed twice is written twice with the same value, and no row tail goes scalar.
template <typename S, typename Body>
inline void for_each_column(int64_t begin, int64_t end, Body&& body) {
  using Vec = at::vec::Vectorized<S>;
  constexpr int64_t kLanes = Vec::size();
  if (end - begin < kLanes) {
    for (int64_t j = begin; j < end; ++j) body(j, Lane<S>{});
    return;
  }
  int64_t j = begin;
  for (; j + kLanes <= end; j += kLanes) body(j, Lane<Vec>{});
  if (j < end) body(end - kLanes, Lane<Vec>{});
}

// ---------------------------------------------------------------------------------------------
// Forward window sums.
// ---------------------------------------------------------------------------------------------

//! Columns [begin, end) of a row.
struct ColumnRange {
  int64_t begin, end;
};

//! The strips of columns the backward processes a row in, one after the other: about
//! kStripColumns wide, so that the ~20 rows of scratch a strip works on stay in the L1 cache
//! however wide the image (the forward works on less scratch and goes by whole rows).
//! Strip k is [k W / n, (k + 1) W / n) with n = max(1, W / kStripColumns): far wider than a
//! vector, so the columns a strip computes with vectors are those the whole row would (bitwise
//! the same results).
constexpr int64_t kStripColumns = 256;
inline int64_t strip_count(int64_t width) { return std::max<int64_t>(1, width / kStripColumns); }
inline ColumnRange strip(int64_t index, int64_t count, int64_t width) {
  return {index * width / count, (index + 1) * width / count};
}
//! `columns` widened by `halo` on both sides, within the row.
inline ColumnRange widened(ColumnRange columns, int64_t halo, int64_t width) {
  return {std::max<int64_t>(0, columns.begin - halo), std::min(width, columns.end + halo)};
}

//! Five rows of `width` values: the 3-row column sums of x, y, x^2, y^2 and x*y.
template <typename S>
struct ColumnSums {
  S* x;
  S* y;
  S* xx;
  S* yy;
  S* xy;
};

//! Vertical part of the window of output row `row`: sums over rows reflect(row-1), row,
//! reflect(row+1) of the (height, width) planes `x` and `y`, at the columns `columns`.
template <typename S>
inline void column_sums(const S* x, const S* y, int64_t height, int64_t width, int64_t row,
                        const ColumnSums<S>& out, ColumnRange columns) {
  const int64_t up = reflect_index(row - 1, height) * width;
  const int64_t centre = row * width;
  const int64_t down = reflect_index(row + 1, height) * width;
  for_each_column<S>(columns.begin, columns.end, [&](int64_t j, auto lane) {
    using T = typename decltype(lane)::type;
    const T x0 = load<T>(x + up + j), x1 = load<T>(x + centre + j), x2 = load<T>(x + down + j);
    const T y0 = load<T>(y + up + j), y1 = load<T>(y + centre + j), y2 = load<T>(y + down + j);
    store(out.x + j, T((x0 + x1) + x2));
    store(out.y + j, T((y0 + y1) + y2));
    store(out.xx + j, T((x0 * x0 + x1 * x1) + x2 * x2));
    store(out.yy + j, T((y0 * y0 + y1 * y1) + y2 * y2));
    store(out.xy + j, T((x0 * y0 + x1 * y1) + x2 * y2));
  });
}

//! Horizontal part: for every column j of `columns`, calls
//! fn(j, sum_x, sum_y, sum_xx, sum_yy, sum_xy) with the full 3x3 window sums (the column sums at
//! j-1 .. j+1), as scalars at the two border columns (reflected), as Vectorized chunks over the
//! interior 1 .. width-2 (for_each_column: its last chunk may overlap the one before it, so `fn`
//! must only store values computed from its inputs).
template <typename S, typename Fn>
inline void for_each_window(const ColumnSums<S>& sums, int64_t width, ColumnRange columns, Fn&& fn) {
  auto window = [&](int64_t j, auto lane) {
    using T = typename decltype(lane)::type;
    if constexpr (std::is_same_v<T, S>) {
      const int64_t left = reflect_index(j - 1, width), right = reflect_index(j + 1, width);
      auto taps = [&](const S* row) { return S((row[left] + row[j]) + row[right]); };
      fn(j, taps(sums.x), taps(sums.y), taps(sums.xx), taps(sums.yy), taps(sums.xy));
    } else {
      auto taps = [&](const S* row) { return T((T::loadu(row + j - 1) + T::loadu(row + j)) + T::loadu(row + j + 1)); };
      fn(j, taps(sums.x), taps(sums.y), taps(sums.xx), taps(sums.yy), taps(sums.xy));
    }
  };
  if (columns.begin == 0) window(int64_t{0}, Lane<S>{});
  for_each_column<S>(std::max<int64_t>(columns.begin, 1), std::min(columns.end, width - 1), window);
  if (columns.end == width && width > 1) window(width - 1, Lane<S>{});
}

//! Whether rows `width` long of S run the window loops with the column sums in registers
//! (for_each_window_in_registers, adjoint_window_row_in_registers): float rows of a whole number
//! of AVX-512 vectors, at least two.
template <typename S>
inline bool rows_in_registers(int64_t width) {
#if defined(CPU_CAPABILITY_AVX512)
  return std::is_same_v<S, float> && width % 16 == 0 && width >= 32;
#else
  return false;
#endif
}

#if defined(CPU_CAPABILITY_AVX512)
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
#endif

//! The windows of a whole output row: calls fn(j, sum_x, sum_y, sum_xx, sum_yy, sum_xy) for every
//! column (see for_each_window), with the column sums in registers for float rows of a whole
//! number of AVX-512 vectors (at least two), else through the scratch rows `scratch`.
template <typename S, typename Fn>
inline void for_each_window_of_row(const S* x, const S* y, int64_t height, int64_t width, int64_t row,
                                   const ColumnSums<S>& scratch, Fn&& fn) {
#if defined(CPU_CAPABILITY_AVX512)
  if constexpr (std::is_same_v<S, float>) {
    if (rows_in_registers<S>(width)) {
      for_each_window_in_registers(x, y, height, width, row, fn);
      return;
    }
  }
#endif
  const ColumnRange columns{0, width};
  column_sums(x, y, height, width, row, scratch, columns);
  for_each_window(scratch, width, columns, fn);
}

// ---------------------------------------------------------------------------------------------
// SSIM from the window sums, and its partial derivatives.
// ---------------------------------------------------------------------------------------------

//! The four factors of SSIM = (A * B) / (C * D) and the two means (docs/operators.md#ssim):
//! A = 2 mu_x mu_y + C1, B = 2 sigma_xy + C2, C = mu_x^2 + mu_y^2 + C1,
//! D = sigma_x^2 + sigma_y^2 + C2, with biased variances E[x^2] - mu^2 and no epsilon.
template <typename T>
struct SsimTerms {
  T mean_x, mean_y, a, b, c, d;
};

template <typename T>
inline SsimTerms<T> ssim_terms(T sum_x, T sum_y, T sum_xx, T sum_yy, T sum_xy) {
  using S = typename ScalarOf<T>::type;
  const T ninth(S(1) / S(9)), two(S(2)), c1{S(kC1)}, c2{S(kC2)};
  const T mean_x = sum_x * ninth, mean_y = sum_y * ninth;
  const T variance_x = sum_xx * ninth - mean_x * mean_x;
  const T variance_y = sum_yy * ninth - mean_y * mean_y;
  const T covariance = sum_xy * ninth - mean_x * mean_y;
  return {mean_x,
          mean_y,
          two * mean_x * mean_y + c1,
          two * covariance + c2,
          (mean_x * mean_x + mean_y * mean_y) + c1,
          (variance_x + variance_y) + c2};
}

template <typename T>
inline T ssim_value(const SsimTerms<T>& t) {
  return (t.a * t.b) / (t.c * t.d);
}

//! Gradient of `weight * SSIM` with respect to the five window sums, expressed as the four
//! coefficients the adjoint window spreads back to the pixels:
//!   grad_x = adj(d_mean_x) + 2 x adj(d_square) + y adj(d_cross),
//!   grad_y = adj(d_mean_y) + 2 y adj(d_square) + x adj(d_cross).
//! `weight` already holds the incoming gradient times 1/9 (the window mean).
//! With N = A B, Q = C D: dS/dmu_x = (2 mu_y (B - A) - 2 mu_x S (D - C)) / Q,
//! dS/dE[x^2] = dS/dE[y^2] = -S C / Q, dS/dE[xy] = 2 A / Q.
template <typename T>
struct SsimCoefficients {
  T d_mean_x, d_mean_y, d_square, d_cross;
};

template <typename T>
inline SsimCoefficients<T> ssim_coefficients(const SsimTerms<T>& t, T weight) {
  using S = typename ScalarOf<T>::type;
  const T two(S(2));
  const T inverse_q = T(S(1)) / (t.c * t.d);
  const T ssim = (t.a * t.b) * inverse_q;
  const T scaled = weight * inverse_q;
  const T numerator_part = two * (t.b - t.a) * scaled;
  const T denominator_part = two * ssim * (t.d - t.c) * scaled;
  return {t.mean_y * numerator_part - t.mean_x * denominator_part,
          t.mean_x * numerator_part - t.mean_y * denominator_part,
          T(S(0)) - ssim * t.c * scaled,
          two * t.a * scaled};
}

// ---------------------------------------------------------------------------------------------
// Adjoint window.
// ---------------------------------------------------------------------------------------------

//! Horizontal adjoint of the reflected 3-tap sum at the columns `columns`:
//! out[j] = wl g[j-1] + g[j] + wr g[j+1] (weights in the header comment; it reads g at
//! j-1 .. j+1 within the row). `out` must not alias `gradient`.
template <typename S>
inline void adjoint_row(const S* gradient, int64_t width, S* out, ColumnRange columns) {
  using Vec = at::vec::Vectorized<S>;
  auto scalar_tap = [&](int64_t j) {
    S value = gradient[j];
    if (j >= 1) {
      value = (j == 1 ? S(2) * gradient[0] : gradient[j - 1]) + value;
    }
    if (j <= width - 2) {
      value = value + (j == width - 2 ? S(2) * gradient[j + 1] : gradient[j + 1]);
    }
    out[j] = value;
  };
  const int64_t lead_end = std::min<int64_t>(columns.end, 2);
  const int64_t interior_begin = std::max<int64_t>(columns.begin, 2);
  const int64_t interior_end = std::max(interior_begin, std::min(columns.end, width - 2));
  for (int64_t j = columns.begin; j < lead_end; ++j) {
    scalar_tap(j);
  }
  // Interior columns 2 .. width-3 have unit weights on both sides (pure stores: for_each_column
  // may compute a column twice).
  for_each_column<S>(interior_begin, interior_end, [&](int64_t j, auto lane) {
    using T = typename decltype(lane)::type;
    if constexpr (std::is_same_v<T, S>) {
      scalar_tap(j);
    } else {
      const Vec value = (Vec::loadu(gradient + j - 1) + Vec::loadu(gradient + j)) + Vec::loadu(gradient + j + 1);
      value.store(out + j);
    }
  });
  for (int64_t j = std::max(interior_end, lead_end); j < columns.end; ++j) {
    scalar_tap(j);
  }
}

//! Vertical adjoint at one row: the rows above / below (nullptr where absent) enter with the
//! weights of the header comment (1 or 2), in the fixed order (above + centre) + below.
template <typename S>
struct AdjointRows {
  const S* above;
  const S* centre;
  const S* below;
  S above_weight;
  S below_weight;

  static AdjointRows at(int64_t row, int64_t height, const S* row_above, const S* row_centre,
                        const S* row_below) {
    return {row >= 1 ? row_above : nullptr, row_centre, row <= height - 2 ? row_below : nullptr,
            S(row == 1 ? 2 : 1), S(row == height - 2 ? 2 : 1)};
  }

  template <typename T>
  T sum(int64_t j) const {
    T value = load<T>(centre + j);
    if (above != nullptr) {
      value = load<T>(above + j) * T(above_weight) + value;
    }
    if (below != nullptr) {
      value = value + load<T>(below + j) * T(below_weight);
    }
    return value;
  }
};

#if defined(CPU_CAPABILITY_AVX512)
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
#endif

}  // namespace CPU_CAPABILITY
}  // namespace asanet::ssim_window
