// The bilinear sampling of inverse_warp (docs/operators.md#inverse_warp) and its backward, one
// row of target pixels at a time, a vector of pixels a step (common/bilinear.h: taps outside the
// image read 0, non-finite samples give NaN).
//
// In this file: the taps of a channel group (load_group_taps: from the pixel-major cells where
// the build reads them there, else gathered from the planar image), the sample and its
// derivatives (bilinear_sample, add_sample_derivatives), the register paths of a single group of
// four channels (sample_one_group, sample_derivatives_of_one_group), and the row loops
// (sample_row, sample_row_backward). The same code for every build: what differs between them
// is in inverse_warp_cells.h. Built per CPU capability, in the namespace CPU_CAPABILITY.
#pragma once

#ifndef CPU_CAPABILITY
#error "inverse_warp_sampling.h is built per CPU capability: include it only from csrc/ops/cpu/vectorized/"
#endif

#include <ATen/cpu/vec/vec.h>

#include <algorithm>
#include <cstdint>
#include <limits>
#include <vector>

#include "common/bilinear.h"
#include "common/streaming_store.h"
#include "cpu/vectorized/inverse_warp_cells.h"
#include "cpu/vectorized/inverse_warp_geometry.h"

namespace asanet::cpu {
namespace CPU_CAPABILITY {

//! The source image of a row's samples: its channel planes (H, W each, rows contiguous) and, where
//! sampling reads taps from them (uses_cell_taps), its pixel-major cells (else nullptr).
template <typename scalar_t>
struct SourceImage {
  const scalar_t* const* planes;
  const PixelMajorCells<scalar_t>* cells;
};

//! The gradients of the backward of a row's samples: `grad_rows`, the row of grad_warped of each
//! channel (nullptr: zeros), in; the gradient of the channels `grad_channels`, out, in that order
//! into `grad_image` (groups of four) and, for a last channel alone, `grad_last` (nullptr where
//! there is none).
template <typename scalar_t>
struct SampleGradients {
  const scalar_t* const* grad_rows;
  PixelMajorCells<scalar_t>* grad_image;
  PaddedPlane<scalar_t>* grad_last;
  const std::vector<int64_t>& grad_channels;
};

// The four taps of channel group `group` for the vector of pixels at u: values[tap][j] for the
// group's channels j (taps 00, 01, 10, 11; 0 outside the image). From the pixel-major copy of
// the image when there is one (float with AVX2 or AVX-512), else gathered from the planar
// image: both read the same values, so every result is bitwise the same either way.
template <typename scalar_t>
void load_group_taps(const SourceImage<scalar_t>& source, const Shape& s, const RowTaps<scalar_t>& taps,
                     const VectorTaps<scalar_t>& t, int64_t u, int64_t group,
                     at::vec::Vectorized<scalar_t> (&values)[4][4]) {
  constexpr int64_t kGroup = PixelMajorCells<scalar_t>::kGroup;
  const scalar_t* const* image = source.planes;
  const PixelMajorCells<scalar_t>* image_cells = source.cells;
  if constexpr (uses_cell_taps<scalar_t>()) {
    if (image_cells) {
      load_cell_taps(*image_cells, group, taps, u, values);
      return;
    }
  }
  for (int64_t j = 0; j < std::min(kGroup, s.channels - group * kGroup); ++j) {
    const scalar_t* channel = image[group * kGroup + j];
    for (int k = 0; k < 4; ++k) values[k][j] = t.sample(channel, k);
  }
}

//! The bilinear sample of channel j of a vector of pixels from its taps v[tap][j] (taps 00, 01,
//! 10, 11), before the non-finite samples are set to NaN.
template <typename scalar_t>
__attribute__((always_inline)) inline at::vec::Vectorized<scalar_t> bilinear_sample(
    const VectorWeights<scalar_t>& t, const at::vec::Vectorized<scalar_t> (&v)[4][4], int64_t j) {
  return t.weight[0] * v[0][j] + t.weight[1] * v[1][j] + t.weight[2] * v[2][j] + t.weight[3] * v[3][j];
}

//! Adds channel j's gradient `grad` times the derivatives of its sample with respect to the
//! sampling coordinates to gu and gv (before "border"'s dx, dy and the NaN of non-finite samples).
template <typename scalar_t>
__attribute__((always_inline)) inline void add_sample_derivatives(const VectorWeights<scalar_t>& t,
                                                                  const at::vec::Vectorized<scalar_t> (&v)[4][4],
                                                                  int64_t j, const at::vec::Vectorized<scalar_t>& grad,
                                                                  at::vec::Vectorized<scalar_t>& gu,
                                                                  at::vec::Vectorized<scalar_t>& gv) {
  const at::vec::Vectorized<scalar_t> one(scalar_t(1));
  gu = gu + grad * ((v[1][j] - v[0][j]) * (one - t.wy) + (v[3][j] - v[2][j]) * t.wy);
  gv = gv + grad * ((v[2][j] - v[0][j]) * (one - t.wx) + (v[3][j] - v[1][j]) * t.wx);
}

// The warp of a training step samples one group of four channels (image and depth), and each
// gets a gradient. For whole vectors of pixels, sample_row (four channels) and the derivative
// pass of sample_row_backward (four channels, every one with a gradient) take these paths: the
// same arithmetic as their general loops (so bitwise the same results), with the group's taps
// in registers and no gather code beside them. The general loops, for any channel count and for
// rows without some gradient, keep the taps in memory. Measured in-process at 640x192,
// B*S = 8, 2 threads (three runs each): the forward 0.72-0.77x its time, the backward
// 0.79-0.85x, the training-shaped photometric path 0.89-0.92x.

//! The vector of pixels at u of the four channels' samples into out[0..3] + u (float, where
//! uses_cell_taps).
template <typename scalar_t>
void sample_one_group(const PixelMajorCells<scalar_t>& image, const RowTaps<scalar_t>& taps, int64_t u,
                      scalar_t* const* out, bool stream_output) {
  using Vec = at::vec::Vectorized<scalar_t>;
  const VectorWeights<scalar_t> t(taps, u);
  const Vec nan(std::numeric_limits<scalar_t>::quiet_NaN());
  Vec v[4][4];  // [tap][channel]
  load_cell_taps(image, 0, taps, u, v);
  for (int j = 0; j < 4; ++j) {
    store_output(out[j] + u, Vec::blendv(nan, bilinear_sample(t, v, j), t.finite), stream_output);
  }
}

//! d(loss)/d(u', v') of the vector of pixels at u into grad_u + u, grad_v + u, from the
//! derivatives of the four channels' samples and their gradients grad_rows[0..3] + u (float,
//! where uses_cell_taps).
template <typename scalar_t>
void sample_derivatives_of_one_group(const PixelMajorCells<scalar_t>& image, const RowTaps<scalar_t>& taps, int64_t u,
                                     const scalar_t* const* grad_rows, scalar_t* grad_u, scalar_t* grad_v) {
  using Vec = at::vec::Vectorized<scalar_t>;
  const VectorWeights<scalar_t> t(taps, u);
  const Vec zero(scalar_t(0)), nan(std::numeric_limits<scalar_t>::quiet_NaN());
  Vec v[4][4];  // [tap][channel]
  load_cell_taps(image, 0, taps, u, v);
  Vec gu(zero), gv(zero);
  for (int j = 0; j < 4; ++j) {
    add_sample_derivatives(t, v, j, Vec::loadu(grad_rows[j] + u), gu, gv);
  }
  Vec::blendv(nan, gu * Vec::loadu(&taps.dx[u]), t.finite).store(grad_u + u);
  Vec::blendv(nan, gv * Vec::loadu(&taps.dy[u]), t.finite).store(grad_v + u);
}

// Samples one row of target pixels from all channels of one source image, a vector of pixels
// at a time (common/bilinear.h: taps outside the image read 0, non-finite samples give NaN; the
// taps come from load_group_taps). `out`: the row of each output channel.
template <typename scalar_t>
void sample_row(const SourceImage<scalar_t>& image, const Shape& s, const RowTaps<scalar_t>& taps,
                scalar_t* const* out, bool stream_output) {
  using Vec = at::vec::Vectorized<scalar_t>;
  const PixelMajorCells<scalar_t>* image_cells = image.cells;
  constexpr int64_t kGroup = PixelMajorCells<scalar_t>::kGroup;
  const Vec nan(std::numeric_limits<scalar_t>::quiet_NaN());
  int64_t u_generic = 0;
  if constexpr (uses_cell_taps<scalar_t>()) {
    if (image_cells && s.channels == kGroup) {
      for (; u_generic + Vec::size() <= s.width; u_generic += Vec::size()) {
        sample_one_group(*image_cells, taps, u_generic, out, stream_output);
      }
    }
  }
  for (int64_t u = u_generic; u < s.width; u += Vec::size()) {
    const int count = static_cast<int>(std::min<int64_t>(Vec::size(), s.width - u));
    const VectorTaps<scalar_t> t(taps, u, s.width, s.height);
    for (int64_t group = 0; group * kGroup < s.channels; ++group) {
      Vec v[4][4];  // [tap][channel of the group]
      load_group_taps(image, s, taps, t, u, group, v);
      for (int64_t j = 0; j < std::min(kGroup, s.channels - group * kGroup); ++j) {
        const Vec value = bilinear_sample(t, v, j);
        store_output(out[group * kGroup + j] + u, Vec::blendv(nan, value, t.finite), count, stream_output);
      }
    }
  }
}

// Backward of sample_row for one row: scatters grad_warped into the image's gradient (when
// asked for) and writes d(loss)/d(u', v') from the bilinear sample into grad_u / grad_v. The
// taps of a vector of pixels are gathered at once; the scatter goes lane by lane (lanes may hit
// the same source pixel), in a fixed order, so the result does not depend on the thread count.
// d(loss)/d(u', v') is written only where `need_geometry`.
template <typename scalar_t>
void sample_row_backward(const SourceImage<scalar_t>& image, const SampleGradients<scalar_t>& gradients,
                         const Shape& s, const RowTaps<scalar_t>& taps, bool need_geometry, scalar_t* grad_u,
                         scalar_t* grad_v) {
  using Vec = at::vec::Vectorized<scalar_t>;
  const PixelMajorCells<scalar_t>* image_cells = image.cells;
  const scalar_t* const* grad_rows = gradients.grad_rows;
  PixelMajorCells<scalar_t>* grad_image = gradients.grad_image;
  PaddedPlane<scalar_t>* grad_last = gradients.grad_last;
  const std::vector<int64_t>& grad_channels = gradients.grad_channels;
  constexpr int64_t kLanes = Vec::size();
  constexpr int64_t kGroup = PixelMajorCells<scalar_t>::kGroup;
  const int64_t width = s.width;
  const int64_t grad_count = static_cast<int64_t>(grad_channels.size()) - (grad_last ? 1 : 0);
  const Vec zero(scalar_t(0)), nan(std::numeric_limits<scalar_t>::quiet_NaN());

  // d(loss)/d(u', v') of the vector of pixels at u, from the derivatives of their samples.
  const auto derivatives = [&](int64_t u) __attribute__((always_inline)) {
    const int count = static_cast<int>(std::min<int64_t>(kLanes, width - u));
    const VectorTaps<scalar_t> t(taps, u, width, s.height);
    Vec gu(zero), gv(zero);
    for (int64_t group = 0; group * kGroup < s.channels; ++group) {
      Vec v[4][4];  // [tap][channel of the group]
      load_group_taps(image, s, taps, t, u, group, v);
      for (int64_t j = 0; j < std::min(kGroup, s.channels - group * kGroup); ++j) {
        const scalar_t* grad_row = grad_rows[group * kGroup + j];
        if (grad_row == nullptr) continue;
        add_sample_derivatives(t, v, j, Vec::loadu(grad_row + u, count), gu, gv);
      }
    }
    Vec::blendv(nan, gu * Vec::loadu(&taps.dx[u]), t.finite).store(grad_u + u, count);
    Vec::blendv(nan, gv * Vec::loadu(&taps.dy[u]), t.finite).store(grad_v + u, count);
  };
  // The vector of pixels at u scattered into the image's gradient.
  const auto scatter = [&](int64_t u) __attribute__((always_inline)) {
    const int count = static_cast<int>(std::min<int64_t>(kLanes, width - u));
    const VectorTaps<scalar_t> t(taps, u, width, s.height);
    for (int64_t group = 0; grad_image && group * kGroup < grad_count; ++group) {
      const int64_t in_group = std::min(kGroup, grad_count - group * kGroup);
      scalar_t top[8][kLanes], bottom[8][kLanes];
      if (in_group < kGroup) {
        std::fill(&top[0][0], &top[0][0] + 8 * kLanes, scalar_t(0));
        std::fill(&bottom[0][0], &bottom[0][0] + 8 * kLanes, scalar_t(0));
      }
      for (int64_t j = 0; j < in_group; ++j) {
        const scalar_t* grad_row = grad_rows[grad_channels[group * kGroup + j]];
        // Non-finite samples scatter nothing; outside taps go to the padding.
        const Vec kept = grad_row ? Vec::blendv(zero, Vec::loadu(grad_row + u, count), t.finite) : zero;
        (kept * t.weight[0]).store(top[j]);
        (kept * t.weight[1]).store(top[kGroup + j]);
        (kept * t.weight[2]).store(bottom[j]);
        (kept * t.weight[3]).store(bottom[kGroup + j]);
      }
      scatter_group<scalar_t, kLanes>(*grad_image, group, taps, u, count, top, bottom);
    }
    if (grad_last) {
      const scalar_t* grad_row = grad_rows[grad_channels.back()];
      const Vec kept = grad_row ? Vec::blendv(zero, Vec::loadu(grad_row + u, count), t.finite) : zero;
      scalar_t weights[4][kLanes];
      for (int k = 0; k < 4; ++k) (kept * t.weight[k]).store(weights[k]);
      scatter_channel<scalar_t, kLanes>(*grad_last, taps, u, count, weights);
    }
  };
  // Two passes over the row, in the order one pass would add (so the sums are bitwise the
  // same): the tap loads of the first, which miss the caches when the taps jump across the
  // image, then go out without the scatter's instructions between them (measured in-process,
  // 640x192, B*S = 8: 0.90-0.96x the backward's time of one pass).
  int64_t u_generic = 0;
  if constexpr (uses_cell_taps<scalar_t>()) {
    const bool every_gradient =
        std::all_of(grad_rows, grad_rows + s.channels, [](const scalar_t* row) { return row != nullptr; });
    if (need_geometry && image_cells && s.channels == kGroup && every_gradient) {
      for (; u_generic + kLanes <= width; u_generic += kLanes) {
        sample_derivatives_of_one_group(*image_cells, taps, u_generic, grad_rows, grad_u, grad_v);
      }
    }
  }
  for (int64_t u = u_generic; need_geometry && u < width; u += kLanes) derivatives(u);
  for (int64_t u = 0; (grad_image || grad_last) && u < width; u += kLanes) scatter(u);
}

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu
