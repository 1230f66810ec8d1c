// The AVX2 register path of the inverse_warp taps: load_cell_taps for float
// (inverse_warp_cells.h, which includes this file in the AVX2 build only).
#pragma once

#if !defined(CPU_CAPABILITY_AVX2)
#error "inverse_warp_cells_avx2.h holds AVX2 code: include it only through inverse_warp_cells.h"
#endif

#include <ATen/cpu/vec/vec.h>

#include <cstdint>

#include "common/bilinear.h"
#include "cpu/vectorized/inverse_warp_cells.h"

namespace asanet::cpu {
namespace CPU_CAPABILITY {

// The 4 taps x 4 channels of one channel group for the 8 pixels at u: values[tap][channel]
// (taps 00, 01, 10, 11). Per pixel, its top and bottom tap pairs are 8 adjacent values of the
// cells; an 8 x 8 transpose in registers turns them into one vector per tap and channel.
template <>
inline void load_cell_taps<float>(const PixelMajorCells<float>& image, int64_t group, const RowTaps<float>& taps,
                                  int64_t u, at::vec::Vectorized<float> (&values)[4][4]) {
  using Vec = at::vec::Vectorized<float>;
  const float* first[8];
  for (int lane = 0; lane < 8; ++lane) first[lane] = image.cell(group, taps.padded_index[u + lane]);
  const int64_t down = image.row_step();
  at::vec::VectorizedN<float, 8> rows;
  for (int bottom = 0; bottom < 2; ++bottom) {
    for (int lane = 0; lane < 8; ++lane) rows[lane] = Vec::loadu(first[lane] + bottom * down);
    at::vec::transpose_block(rows);
    for (int j = 0; j < 4; ++j) {
      values[2 * bottom][j] = rows[j];
      values[2 * bottom + 1][j] = rows[4 + j];
    }
  }
}

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu
