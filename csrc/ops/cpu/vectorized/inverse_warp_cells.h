// The pixel-major copies of an image and of its gradient for the inverse_warp kernels
// (inverse_warp_kernels.cpp), and the scatter into them.
//
// In this file: PixelMajorCells (groups of four channels, pixel-major, padded), PaddedPlane (one
// channel alone, planar, padded), the scatter of a vector of pixels' bilinear contributions into
// either (scatter_group, scatter_channel), and the choice of how sampling reads its taps
// (uses_cell_taps, load_cell_taps). The differences between the builds live here: the AVX2 and
// AVX-512 builds read float taps from the cells with transposes in registers
// (inverse_warp_cells_avx2.h, inverse_warp_cells_avx512.h, included at the end in their build
// only) and fill the cells with 256-bit transposes (PixelMajorCells::load_planar); the generic
// build, and double everywhere, gather taps from the planar image (common/bilinear.h). Built per
// CPU capability, in the namespace CPU_CAPABILITY.
#pragma once

#ifndef CPU_CAPABILITY
#error "inverse_warp_cells.h is built per CPU capability: include it only from csrc/ops/cpu/vectorized/"
#endif

#include <ATen/cpu/vec/vec.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <type_traits>

#if defined(CPU_CAPABILITY_AVX2) || defined(CPU_CAPABILITY_AVX512)
#include <immintrin.h>
#endif

#include "common/aligned_buffer.h"
#include "common/bilinear.h"
#include "common/streaming_store.h"

namespace asanet::cpu {
namespace CPU_CAPABILITY {

// One source image (or its gradient) in groups of four channels (whichever parts of src they
// come from), pixel-major ((H + 5) x (W + 5)
// x 4 per group), zero-padded by 2 pixels before and 3 after each row and column. The two
// horizontal taps of a row are then 8 adjacent values, and a tap outside the image reads or
// writes the padding: every saturated tap (in [-2, size + 2]) has a cell, the padding of an
// image stays 0 (outside taps read 0 without a test), and gradient scattered into it is dropped.
// The backward scatters one 4-wide read-modify-write per tap instead of four scalar ones spread
// over four planes; with AVX2 or AVX-512, float taps are read as rows of 8 values and transposed in
// registers instead of gathered lane by lane (load_cell_taps).
//
// A thread keeps its cells from one image to the next. An image's copy zeroes its padding once
// (load_planar then writes every cell inside the image); a gradient starts as zeros, and
// move_to_planar leaves it zeros again for the next image's scatter, row by row while each row is
// in the cache, instead of a separate pass over the whole buffer.
enum class CellContents { kImage, kGradient };

template <typename scalar_t>
class PixelMajorCells {
 public:
  static constexpr int64_t kGroup = 4, kPadBefore = kTapPadBefore, kPadAfter = kTapPadAfter;

  PixelMajorCells(int64_t channels, int64_t height, int64_t width, CellContents contents)
      : channels_(channels), height_(height), width_(width), padded_width_(width + kPadBefore + kPadAfter),
        group_size_((height + kPadBefore + kPadAfter) * padded_width_ * kGroup),
        cells_((channels + kGroup - 1) / kGroup * group_size_,
               contents == CellContents::kImage ? InitialValues::kUnset : InitialValues::kZeros) {
    if (contents == CellContents::kImage) zero_padding();
  }

  //! First value of the cell of pixel (x, y) (may lie in the padding) in a channel group.
  scalar_t* cell(int64_t group, int64_t x, int64_t y) {
    return cells_.data() + group * group_size_ + ((y + kPadBefore) * padded_width_ + x + kPadBefore) * kGroup;
  }
  const scalar_t* cell(int64_t group, int64_t x, int64_t y) const {
    return const_cast<PixelMajorCells*>(this)->cell(group, x, y);
  }
  //! First value of the cell of a tap given by its padded index (RowTaps::padded_index).
  scalar_t* cell(int64_t group, TapIndex<scalar_t> padded_index) {
    return cells_.data() + group * group_size_ + static_cast<int64_t>(padded_index) * kGroup;
  }
  const scalar_t* cell(int64_t group, TapIndex<scalar_t> padded_index) const {
    return const_cast<PixelMajorCells*>(this)->cell(group, padded_index);
  }
  int64_t row_step() const { return padded_width_ * kGroup; }

  //! Fills the cells inside the image from its channel planes (H, W each; the padding stays 0):
  //! in registers for float with AVX2 or AVX-512 (the builds that read taps from cells), else one by one.
  void load_planar(const scalar_t* const* planes) {
    for (int64_t group = 0; group * kGroup < channels_; ++group) {
      const int64_t in_group = std::min(kGroup, channels_ - group * kGroup);
      for (int64_t y = 0; y < height_; ++y) {
        scalar_t* row = cell(group, 0, y);
        const scalar_t* in_rows[kGroup] = {};
        for (int64_t j = 0; j < in_group; ++j) in_rows[j] = planes[group * kGroup + j] + y * width_;
        int64_t x = 0;
#if defined(CPU_CAPABILITY_AVX2) || defined(CPU_CAPABILITY_AVX512)
        if constexpr (std::is_same_v<scalar_t, float>) {
          for (; x + 8 <= width_; x += 8) interleave_eight_pixels(in_rows, x, in_group, row + x * kGroup);
        }
#endif
        for (; x < width_; ++x) {
          for (int64_t j = 0; j < kGroup; ++j) row[x * kGroup + j] = j < in_group ? in_rows[j][x] : scalar_t(0);
        }
      }
    }
  }

  //! Writes the cells inside the image into its channel planes (H, W each: the gradient), row by
  //! row through a buffer, streamed where `stream_output` (common/streaming_store.h), and leaves
  //! every cell 0, padding included (a gradient's scatter writes there too).
  void move_to_planar(scalar_t* const* planes, bool stream_output) {
    const int64_t pitch = aligned_row_pitch<scalar_t>(width_);
    AlignedBuffer<scalar_t> buffer(kGroup * pitch);
    for (int64_t group = 0; group * kGroup < channels_; ++group) {
      const int64_t in_group = std::min(kGroup, channels_ - group * kGroup);
      zero_rows(group, -kPadBefore, 0);
      for (int64_t y = 0; y < height_; ++y) {
        const scalar_t* row = cell(group, 0, y);
        int64_t x = 0;
        for (; x + 8 <= width_; x += 8) {
          // Rows of 8 values starting at each of 8 pixels (overlapping, ld = 4): the first
          // four rows of the transpose are the four channels of pixels x .. x + 7 (the last
          // row reads pixel x + 8, at worst a padding cell).
          scalar_t block[8][8];
          at::vec::transpose_mxn<scalar_t, 8, 8>(row + x * kGroup, kGroup, &block[0][0], 8);
          for (int64_t j = 0; j < in_group; ++j) std::copy(block[j], block[j] + 8, buffer.data() + j * pitch + x);
        }
        for (; x < width_; ++x) {
          for (int64_t j = 0; j < in_group; ++j) buffer[j * pitch + x] = row[x * kGroup + j];
        }
        for (int64_t j = 0; j < in_group; ++j) {
          copy_row(buffer.data() + j * pitch, width_, planes[group * kGroup + j] + y * width_, stream_output);
        }
        zero_rows(group, y, y + 1);
      }
      zero_rows(group, height_, height_ + kPadAfter);
    }
  }

 private:
  //! Zeroes the whole padded rows [first, last) of a group (rows may lie in the padding).
  void zero_rows(int64_t group, int64_t first, int64_t last) {
    std::fill(cell(group, -kPadBefore, first), cell(group, -kPadBefore, last), scalar_t(0));
  }

  //! Zeroes the padding of every group: its rows above and below the image, and the columns
  //! before and after each row.
  void zero_padding() {
    for (int64_t group = 0; group * kGroup < channels_; ++group) {
      zero_rows(group, -kPadBefore, 0);
      for (int64_t y = 0; y < height_; ++y) {
        std::fill(cell(group, -kPadBefore, y), cell(group, 0, y), scalar_t(0));
        std::fill(cell(group, width_, y), cell(group, -kPadBefore, y + 1), scalar_t(0));
      }
      zero_rows(group, height_, height_ + kPadAfter);
    }
  }

#if defined(CPU_CAPABILITY_AVX2) || defined(CPU_CAPABILITY_AVX512)
  //! The cells of the 8 pixels from x of `channels` (1 to 4) rows, missing channels 0: a
  //! 4 x 8 -> 8 x 4 transpose in registers, written as four rows of 8 values.
  static void interleave_eight_pixels(const float* const* rows, int64_t x, int64_t channels, float* out) {
    const __m256 zero = _mm256_setzero_ps();
    const __m256 c0 = _mm256_loadu_ps(rows[0] + x);
    const __m256 c1 = channels > 1 ? _mm256_loadu_ps(rows[1] + x) : zero;
    const __m256 c2 = channels > 2 ? _mm256_loadu_ps(rows[2] + x) : zero;
    const __m256 c3 = channels > 3 ? _mm256_loadu_ps(rows[3] + x) : zero;
    // Pixel pairs (p, p + 4) per 128-bit lane: t0 = p0 p1 | p4 p5 of channels 0, 1 ...
    const __m256 t0 = _mm256_unpacklo_ps(c0, c1), t1 = _mm256_unpackhi_ps(c0, c1);
    const __m256 t2 = _mm256_unpacklo_ps(c2, c3), t3 = _mm256_unpackhi_ps(c2, c3);
    // ... then whole cells: u0 = cell p0 | cell p4, u1 = p1 | p5, u2 = p2 | p6, u3 = p3 | p7.
    const __m256 u0 = _mm256_shuffle_ps(t0, t2, _MM_SHUFFLE(1, 0, 1, 0));
    const __m256 u1 = _mm256_shuffle_ps(t0, t2, _MM_SHUFFLE(3, 2, 3, 2));
    const __m256 u2 = _mm256_shuffle_ps(t1, t3, _MM_SHUFFLE(1, 0, 1, 0));
    const __m256 u3 = _mm256_shuffle_ps(t1, t3, _MM_SHUFFLE(3, 2, 3, 2));
    _mm256_storeu_ps(out, _mm256_permute2f128_ps(u0, u1, 0x20));       // p0 p1
    _mm256_storeu_ps(out + 8, _mm256_permute2f128_ps(u2, u3, 0x20));   // p2 p3
    _mm256_storeu_ps(out + 16, _mm256_permute2f128_ps(u0, u1, 0x31));  // p4 p5
    _mm256_storeu_ps(out + 24, _mm256_permute2f128_ps(u2, u3, 0x31));  // p6 p7
  }
#endif

  int64_t channels_, height_, width_, padded_width_, group_size_;
  AlignedBuffer<scalar_t> cells_;
};

// The gradient of one channel alone (a group of four would carry three channels of zeros),
// planar and padded like PixelMajorCells: a tap outside the image (saturated into [-2, size + 2])
// writes into the padding, which is dropped. Its scatter is one scalar update per tap.
template <typename scalar_t>
class PaddedPlane {
 public:
  static constexpr int64_t kPadBefore = PixelMajorCells<scalar_t>::kPadBefore;
  static constexpr int64_t kPadAfter = PixelMajorCells<scalar_t>::kPadAfter;

  PaddedPlane(int64_t height, int64_t width)
      : height_(height), width_(width), padded_width_(width + kPadBefore + kPadAfter),
        values_((height + kPadBefore + kPadAfter) * padded_width_) {}

  //! The value of pixel (x, y) (may lie in the padding).
  scalar_t* at(int64_t x, int64_t y) { return values_.data() + (y + kPadBefore) * padded_width_ + x + kPadBefore; }
  //! The value of a tap given by its padded index (RowTaps::padded_index).
  scalar_t* at(TapIndex<scalar_t> padded_index) { return values_.data() + padded_index; }
  int64_t row_step() const { return padded_width_; }
  //! Writes the values inside the image into an (H, W) plane, streamed where `stream_output`,
  //! and leaves every value 0, padding included, as PixelMajorCells::move_to_planar does.
  void move_to_planar(scalar_t* out, bool stream_output) {
    zero_rows(-kPadBefore, 0);
    for (int64_t y = 0; y < height_; ++y) {
      copy_row(at(0, y), width_, out + y * width_, stream_output);
      zero_rows(y, y + 1);
    }
    zero_rows(height_, height_ + kPadAfter);
  }

 private:
  //! Zeroes the whole padded rows [first, last) (rows may lie in the padding).
  void zero_rows(int64_t first, int64_t last) {
    std::fill(at(-kPadBefore, first), at(-kPadBefore, last), scalar_t(0));
  }

  int64_t height_, width_, padded_width_;
  AlignedBuffer<scalar_t> values_;
};

// cell[0..3] += values[0..3] as one 4-wide vector operation (GCC/Clang vector extension: the
// compiler's auto-vectoriser did not always see it through the lane loops).
typedef float FloatCell __attribute__((vector_size(4 * sizeof(float))));
typedef double DoubleCell __attribute__((vector_size(4 * sizeof(double))));

template <typename scalar_t>
inline void add_cell(scalar_t* cell, const scalar_t* values) {
  using Cell = std::conditional_t<std::is_same_v<scalar_t, float>, FloatCell, DoubleCell>;
  static_assert(sizeof(Cell) == 4 * sizeof(scalar_t), "a cell holds four values");
  Cell sum, addend;
  std::memcpy(&sum, cell, sizeof(Cell));
  std::memcpy(&addend, values, sizeof(Cell));
  sum += addend;
  std::memcpy(cell, &sum, sizeof(Cell));
}

// Scatters one channel group of a vector of pixels: top[tap * 4 + j][lane] holds the
// contribution of channel j to the left (tap 0) and right (tap 1) top taps, bottom the same for
// the bottom taps. Transposed to one row of 8 values per lane: the left and right cells.
// (Inlined by force, as scatter_channel: called out of line, its arrays go through the stack.)
template <typename scalar_t, int64_t kLanes>
__attribute__((always_inline)) inline void scatter_group(PixelMajorCells<scalar_t>& gradient, int64_t group,
                                                         const RowTaps<scalar_t>& taps, int64_t u, int count,
                                                         const scalar_t (&top)[8][kLanes],
                                                         const scalar_t (&bottom)[8][kLanes]) {
  scalar_t top_lanes[kLanes][8], bottom_lanes[kLanes][8];
  at::vec::transpose_mxn<scalar_t, 8, kLanes>(&top[0][0], kLanes, &top_lanes[0][0], 8);
  at::vec::transpose_mxn<scalar_t, 8, kLanes>(&bottom[0][0], kLanes, &bottom_lanes[0][0], 8);
  const int64_t down = gradient.row_step();
  scalar_t* cells[kLanes];
  for (int lane = 0; lane < count; ++lane) cells[lane] = gradient.cell(group, taps.padded_index[u + lane]);
  // Left taps of every lane first, then right taps: neighbouring pixels share taps, and
  // back-to-back updates of one cell would wait on each other's stores.
  for (int lane = 0; lane < count; ++lane) {
    add_cell(cells[lane], top_lanes[lane]);
    add_cell(cells[lane] + down, bottom_lanes[lane]);
  }
  for (int lane = 0; lane < count; ++lane) {
    add_cell(cells[lane] + 4, top_lanes[lane] + 4);
    add_cell(cells[lane] + down + 4, bottom_lanes[lane] + 4);
  }
}

// scatter_group for one channel alone: the contributions of its vector of pixels to the taps
// 00, 01, 10, 11 (weights[tap][lane]), added in the same order as scatter_group adds them (left
// taps of every lane, then right taps), so the sums are bitwise those of a group of four.
template <typename scalar_t, int64_t kLanes>
__attribute__((always_inline)) inline void scatter_channel(PaddedPlane<scalar_t>& gradient,
                                                           const RowTaps<scalar_t>& taps, int64_t u, int count,
                                                           const scalar_t (&weights)[4][kLanes]) {
  const int64_t down = gradient.row_step();
  scalar_t* cells[kLanes];
  for (int lane = 0; lane < count; ++lane) cells[lane] = gradient.at(taps.padded_index[u + lane]);
  for (int lane = 0; lane < count; ++lane) {
    cells[lane][0] += weights[0][lane];
    cells[lane][down] += weights[2][lane];
  }
  for (int lane = 0; lane < count; ++lane) {
    cells[lane][1] += weights[1][lane];
    cells[lane][down + 1] += weights[3][lane];
  }
}

#if defined(CPU_CAPABILITY_AVX2) || defined(CPU_CAPABILITY_AVX512)
constexpr bool kCellTapsAvailable = true;
#else
constexpr bool kCellTapsAvailable = false;
#endif

//! Whether sampling reads taps from PixelMajorCells (float with AVX2 or AVX-512) rather than gathering
//! them (gathers are slow: microcoded on CPUs with the Gather Data Sampling mitigation).
template <typename scalar_t>
constexpr bool uses_cell_taps() {
  return kCellTapsAvailable && std::is_same_v<scalar_t, float>;
}

//! The 4 taps x 4 channels of channel group `group` for the vector of pixels at u, read from
//! the cells: values[tap][channel] (taps 00, 01, 10, 11). Defined for float by the builds where
//! uses_cell_taps<float>() (inverse_warp_cells_avx2.h, inverse_warp_cells_avx512.h); callers
//! reach it only under `if constexpr (uses_cell_taps<scalar_t>())`.
template <typename scalar_t>
void load_cell_taps(const PixelMajorCells<scalar_t>& image, int64_t group, const RowTaps<scalar_t>& taps, int64_t u,
                    at::vec::Vectorized<scalar_t> (&values)[4][4]);

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu

#if defined(CPU_CAPABILITY_AVX512)
#include "cpu/vectorized/inverse_warp_cells_avx512.h"
#elif defined(CPU_CAPABILITY_AVX2)
#include "cpu/vectorized/inverse_warp_cells_avx2.h"
#endif
