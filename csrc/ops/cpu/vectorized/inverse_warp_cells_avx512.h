// The AVX-512 register path of the inverse_warp taps: load_cell_taps for float, 16 pixels a
// step, and the transpose it is built on (inverse_warp_cells.h, which includes this file in the
// AVX-512 build only).
#pragma once

#if !defined(CPU_CAPABILITY_AVX512)
#error "inverse_warp_cells_avx512.h holds AVX-512 code: include it only through inverse_warp_cells.h"
#endif

#include <ATen/cpu/vec/vec.h>
#include <immintrin.h>

#include <cstdint>

#include "common/bilinear.h"
#include "cpu/vectorized/inverse_warp_cells.h"

namespace asanet::cpu {
namespace CPU_CAPABILITY {

// The 4 taps x 4 channels of one channel group for the 16 pixels at u: each 512-bit register
// holds the 8 values of pixel k in its low half and of pixel k + 8 in its high half; an 8 x 8
// transpose within each half (the AVX2 one, with the 128-bit lane exchange done by
// permutex2var) gives one 16-lane vector per tap and channel, its lanes in pixel order.
//
// transpose_two_halves: row j of each half's transpose, value j of the 8 pixels (channel j of the
// left tap for j < 4, channel j - 4 of the right tap after).
inline void transpose_two_halves(const __m512 (&r)[8], __m512 (&out)[8]) {
  // Result lanes (in 128-bit blocks): [a0 b0 a2 b2] and [a1 b1 a3 b3].
  const __m512i low_blocks = _mm512_setr_epi32(0, 1, 2, 3, 16, 17, 18, 19, 8, 9, 10, 11, 24, 25, 26, 27);
  const __m512i high_blocks = _mm512_setr_epi32(4, 5, 6, 7, 20, 21, 22, 23, 12, 13, 14, 15, 28, 29, 30, 31);
  const __m512 t0 = _mm512_unpacklo_ps(r[0], r[1]), t1 = _mm512_unpackhi_ps(r[0], r[1]);
  const __m512 t2 = _mm512_unpacklo_ps(r[2], r[3]), t3 = _mm512_unpackhi_ps(r[2], r[3]);
  const __m512 t4 = _mm512_unpacklo_ps(r[4], r[5]), t5 = _mm512_unpackhi_ps(r[4], r[5]);
  const __m512 t6 = _mm512_unpacklo_ps(r[6], r[7]), t7 = _mm512_unpackhi_ps(r[6], r[7]);
  const __m512 s0 = _mm512_shuffle_ps(t0, t2, _MM_SHUFFLE(1, 0, 1, 0));
  const __m512 s1 = _mm512_shuffle_ps(t0, t2, _MM_SHUFFLE(3, 2, 3, 2));
  const __m512 s2 = _mm512_shuffle_ps(t1, t3, _MM_SHUFFLE(1, 0, 1, 0));
  const __m512 s3 = _mm512_shuffle_ps(t1, t3, _MM_SHUFFLE(3, 2, 3, 2));
  const __m512 s4 = _mm512_shuffle_ps(t4, t6, _MM_SHUFFLE(1, 0, 1, 0));
  const __m512 s5 = _mm512_shuffle_ps(t4, t6, _MM_SHUFFLE(3, 2, 3, 2));
  const __m512 s6 = _mm512_shuffle_ps(t5, t7, _MM_SHUFFLE(1, 0, 1, 0));
  const __m512 s7 = _mm512_shuffle_ps(t5, t7, _MM_SHUFFLE(3, 2, 3, 2));
  out[0] = _mm512_permutex2var_ps(s0, low_blocks, s4);
  out[1] = _mm512_permutex2var_ps(s1, low_blocks, s5);
  out[2] = _mm512_permutex2var_ps(s2, low_blocks, s6);
  out[3] = _mm512_permutex2var_ps(s3, low_blocks, s7);
  out[4] = _mm512_permutex2var_ps(s0, high_blocks, s4);
  out[5] = _mm512_permutex2var_ps(s1, high_blocks, s5);
  out[6] = _mm512_permutex2var_ps(s2, high_blocks, s6);
  out[7] = _mm512_permutex2var_ps(s3, high_blocks, s7);
}
template <>
inline void load_cell_taps<float>(const PixelMajorCells<float>& image, int64_t group, const RowTaps<float>& taps,
                                  int64_t u, at::vec::Vectorized<float> (&values)[4][4]) {
  const int64_t down = image.row_step();
  // Each lane's top and bottom rows loaded together: two addresses live at a time (all 32 at
  // once went through vector registers and back for want of general ones: 0.96-0.97x the time).
  __m512 top[8], bottom[8];
  for (int k = 0; k < 8; ++k) {
    const float* low = image.cell(group, taps.padded_index[u + k]);
    const float* high = image.cell(group, taps.padded_index[u + k + 8]);
    top[k] = _mm512_insertf32x8(_mm512_castps256_ps512(_mm256_loadu_ps(low)), _mm256_loadu_ps(high), 1);
    bottom[k] =
        _mm512_insertf32x8(_mm512_castps256_ps512(_mm256_loadu_ps(low + down)), _mm256_loadu_ps(high + down), 1);
  }
  __m512 out[8];
  transpose_two_halves(top, out);
  for (int j = 0; j < 4; ++j) {
    values[0][j] = out[j];
    values[1][j] = out[4 + j];
  }
  transpose_two_halves(bottom, out);
  for (int j = 0; j < 4; ++j) {
    values[2][j] = out[j];
    values[3][j] = out[4 + j];
  }
}

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu
