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
// In this file, in order: the scalar / vector helpers, the window sums through scratch rows, the
// SSIM terms and their partial derivatives, the adjoint window, then the choice of the row loop
// (rows_in_registers, for_each_window_of_row). The AVX-512 build also keeps whole rows of column
// sums in registers and specialises a few helpers with mask registers: common/ssim_window_avx512.h,
// included here in that build only. Everything else is the same code for the generic, AVX2 and
// AVX-512 builds.
//
// Compiled once per CPU capability (the translation units of csrc/ops/cpu/vectorized/), so it
// lives in the namespace asanet::cpu::CPU_CAPABILITY, as every per-capability header does.
#pragma once

#ifndef CPU_CAPABILITY
#error "ssim_window.h is built per CPU capability: include it only from csrc/ops/cpu/vectorized/"
#endif

#include <ATen/cpu/vec/vec.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <type_traits>

namespace asanet::cpu {
namespace CPU_CAPABILITY {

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
  // The row below `down` is the one the next output row reads first: asked for now, it arrives
  // from memory while this row is summed.
  const int64_t ahead = row + 2 < height ? (row + 2) * width : down;
  for_each_column<S>(columns.begin, columns.end, [&](int64_t j, auto lane) {
    using T = typename decltype(lane)::type;
    __builtin_prefetch(x + ahead + j);
    __builtin_prefetch(y + ahead + j);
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

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu

#if defined(CPU_CAPABILITY_AVX512)
#include "common/ssim_window_avx512.h"
#endif

namespace asanet::cpu {
namespace CPU_CAPABILITY {

// ---------------------------------------------------------------------------------------------
// The row loops: column sums in registers where this build has them, else through scratch rows.
// ---------------------------------------------------------------------------------------------

#if !defined(CPU_CAPABILITY_AVX512)
//! Whether rows `width` long of S run the window loops with the column sums in registers
//! (for_each_window_in_registers, adjoint_window_row_in_registers): only in the AVX-512 build
//! (common/ssim_window_avx512.h).
template <typename S>
inline bool rows_in_registers(int64_t width) {
  return false;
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

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu
