// inverse_warp on the CPU (docs/operators.md#inverse_warp, paper eq. 1-2): forward and hand-written
// backward.
//
// Per target pixel p = (u, v, 1):  X = depth(p) K^-1 p,  X' = R(p) X + t(p),
// z = max(X'_z, 1e-3),  (u', v') = (K X')_xy / z,  warped = bilinear(src, u', v').
//
// Each image row is processed in steps over structure-of-arrays row buffers: the projection of
// the whole row (a branch-free loop the compiler vectorises), the taps of the row (at::vec), then
// the sampling of a vector of pixels at a time, with masks for the taps outside the image
// (common/bilinear.h). The taps are gathered from the planar image or, for float with AVX2 or AVX-512, read
// from a pixel-major copy of it (PixelMajorCells: rows of 8 values, transposed in registers).
// The backward goes over each row twice, first for the derivatives of the samples (the taps
// again), then to scatter into a pixel-major copy of the image's gradient (one 4-wide update per
// tap, lane by lane: lanes may hit the same source pixel), converted to planar at the end; then
// it applies a vectorised chain rule to depth and pose. Taps address the padded copies by one
// index each (RowTaps::padded_index). Built once per CPU capability (see
// inverse_warp_kernels.h); everything lives in the namespace named by CPU_CAPABILITY.
//
// Deterministic by construction: the forward writes every output element from one thread; in
// the backward each batch element is one chunk of work (common/chunk_queue.h), run by one thread
// (the scatter into grad_src may reach any row of its image) visiting pixels in a fixed order,
// and a global pose's gradient is summed per row (vector lanes, then double), then the row sums
// in row order. Nothing depends on the thread count or on which thread takes which chunk.
#include "inverse_warp_kernels.h"

#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>
#include <ATen/cpu/vec/vec.h>

#include <algorithm>
#include <cstring>
#include <limits>
#include <optional>
#include <type_traits>
#include <vector>

#include "common/bilinear.h"
#include "common/chunk_queue.h"
#include "common/streaming_store.h"

namespace asanet::cpu {
namespace CPU_CAPABILITY {
namespace {

//! The clamp of the source-camera z (MIN_SOURCE_Z of python/asanet/ops/reference.py); not MIN_DEPTH, DepthNet's range.
constexpr double kMinSourceZ = 1e-3;
//! Rows per chunk of parallel work (common/chunk_queue.h) where the forward goes by rows.
constexpr int64_t kRowsPerChunk = 8;

template <typename scalar_t>
struct Camera {
  scalar_t k[9];
  scalar_t k_inv[9];
};

template <typename scalar_t>
std::vector<Camera<scalar_t>> load_cameras(const at::Tensor& camera) {
  const double* values = camera.const_data_ptr<double>();
  std::vector<Camera<scalar_t>> cameras(camera.size(0));
  for (size_t b = 0; b < cameras.size(); ++b) {
    for (int i = 0; i < 9; ++i) {
      cameras[b].k[i] = static_cast<scalar_t>(values[b * 18 + i]);
      cameras[b].k_inv[i] = static_cast<scalar_t>(values[b * 18 + 9 + i]);
    }
  }
  return cameras;
}

struct Shape {
  int64_t batch, channels, height, width;
  bool per_pixel_pose;
  int64_t plane() const { return height * width; }
};

//! The shape of the image that src's parts make together: their channels one after the other.
Shape shape_of(at::TensorList src, const at::Tensor& src_T_tgt) {
  int64_t channels = 0;
  for (const at::Tensor& part : src) channels += part.size(1);
  return {src[0].size(0), channels, src[0].size(2), src[0].size(3), src_T_tgt.dim() == 5};
}

//! The channel count of each part of src.
std::vector<int64_t> part_channels(at::TensorList src) {
  std::vector<int64_t> channels;
  for (const at::Tensor& part : src) channels.push_back(part.size(1));
  return channels;
}

// The channel planes of the image made of src's parts (or of the matching parts of an output or
// a gradient), each part (B, C_i, H, W) with contiguous rows: row v of channel c of batch element
// b starts at first[c] + b * batch_stride[c] + v * row_stride[c] (the strides of its part: a
// channel slice, or a gradient broadcast over rows, is read in place); nullptr for the channels
// of a part that is not given (undefined or empty: not needed, or zeros).
template <typename T>
struct ChannelPlanes {
  std::vector<T*> first;
  std::vector<int64_t> batch_stride, row_stride;

  //! `tensors` holds one tensor per part, of channels[i] channels (or an undefined/empty one).
  ChannelPlanes(at::TensorList tensors, const std::vector<int64_t>& channels) {
    using scalar_t = std::remove_const_t<T>;
    for (size_t i = 0; i < channels.size(); ++i) {
      const at::Tensor& part = tensors[i];
      const bool given = part.defined() && part.numel() > 0;
      T* data = nullptr;
      if (given) {
        if constexpr (std::is_const_v<T>) {
          data = part.const_data_ptr<scalar_t>();
        } else {
          data = part.mutable_data_ptr<scalar_t>();
        }
      }
      for (int64_t c = 0; c < channels[i]; ++c) {
        first.push_back(given ? data + c * part.stride(1) : nullptr);
        batch_stride.push_back(given ? part.stride(0) : 0);
        row_stride.push_back(given ? part.stride(2) : 0);
      }
    }
  }
  ChannelPlanes(at::TensorList tensors, at::TensorList src) : ChannelPlanes(tensors, part_channels(src)) {}

  int64_t channels() const { return static_cast<int64_t>(first.size()); }
  bool any() const {
    return std::any_of(first.begin(), first.end(), [](T* plane) { return plane != nullptr; });
  }
  //! Row v of channel c of batch element b (nullptr where not given).
  T* row(int64_t b, int64_t c, int64_t v) const {
    return first[c] ? first[c] + b * batch_stride[c] + v * row_stride[c] : nullptr;
  }
  //! Writes row v of every channel of batch element b into `rows` (channels() entries); row 0
  //! of a contiguous part is its plane.
  void of_row(int64_t b, int64_t v, std::vector<T*>& rows) const {
    rows.resize(first.size());
    for (size_t c = 0; c < first.size(); ++c) rows[c] = row(b, static_cast<int64_t>(c), v);
  }
};

// K^-1 (u, v, 1) = step * u + base(v) along a row.
template <typename scalar_t>
struct RowRays {
  scalar_t base[3];
  scalar_t step[3];
  RowRays(const Camera<scalar_t>& camera, int64_t v) {
    const scalar_t pv = static_cast<scalar_t>(v);
    for (int i = 0; i < 3; ++i) {
      base[i] = camera.k_inv[3 * i + 1] * pv + camera.k_inv[3 * i + 2];
      step[i] = camera.k_inv[3 * i];
    }
  }
};

// Projects one row of target pixels into the source camera: (u', v'), clamped and unclamped z.
// `pose` is the row's first per-pixel pose (12 values a pixel) or the global pose.
template <typename scalar_t, bool kPerPixelPose>
void project_row(const Camera<scalar_t>& camera, const RowRays<scalar_t>& rays, const scalar_t* pose,
                 const scalar_t* depth, int64_t width, scalar_t* __restrict u_src, scalar_t* __restrict v_src,
                 scalar_t* __restrict z_clamped, scalar_t* __restrict z_unclamped) {
  // Local copies: the loop-invariant values stay in registers and the loop vectorises.
  const scalar_t k0 = camera.k[0], k1 = camera.k[1], k2 = camera.k[2];
  const scalar_t k3 = camera.k[3], k4 = camera.k[4], k5 = camera.k[5];
  const scalar_t b0 = rays.base[0], b1 = rays.base[1], b2 = rays.base[2];
  const scalar_t s0 = rays.step[0], s1 = rays.step[1], s2 = rays.step[2];
  scalar_t global[12];
  for (int i = 0; i < 12; ++i) global[i] = kPerPixelPose ? scalar_t(0) : pose[i];
  const scalar_t min_depth = static_cast<scalar_t>(kMinSourceZ);
  const int32_t count = static_cast<int32_t>(width);
  for (int32_t u = 0; u < count; ++u) {
    const scalar_t* T = kPerPixelPose ? pose + 12 * static_cast<int64_t>(u) : global;
    const scalar_t pu = static_cast<scalar_t>(u), d = depth[u];
    const scalar_t x = d * (s0 * pu + b0), y = d * (s1 * pu + b1), z = d * (s2 * pu + b2);
    const scalar_t xs = T[0] * x + T[1] * y + T[2] * z + T[3];
    const scalar_t ys = T[4] * x + T[5] * y + T[6] * z + T[7];
    const scalar_t zs = T[8] * x + T[9] * y + T[10] * z + T[11];
    // NaN stays NaN: the comparison is false.
    const scalar_t zc = zs < min_depth ? min_depth : zs;
    u_src[u] = (k0 * xs + k1 * ys + k2 * zs) / zc;
    v_src[u] = (k3 * xs + k4 * ys + k5 * zs) / zc;
    z_clamped[u] = zc;
    z_unclamped[u] = zs;
  }
}

template <typename scalar_t>
void project_row(bool per_pixel_pose, const Camera<scalar_t>& camera, const RowRays<scalar_t>& rays,
                 const scalar_t* pose, const scalar_t* depth, int64_t width, scalar_t* u_src, scalar_t* v_src,
                 scalar_t* z_clamped, scalar_t* z_unclamped) {
  if (per_pixel_pose) {
    project_row<scalar_t, true>(camera, rays, pose, depth, width, u_src, v_src, z_clamped, z_unclamped);
  } else {
    project_row<scalar_t, false>(camera, rays, pose, depth, width, u_src, v_src, z_clamped, z_unclamped);
  }
}

// One source image (or its gradient) in groups of four channels (whichever parts of src they
// come from), pixel-major ((H + 5) x (W + 5)
// x 4 per group), zero-padded by 2 pixels before and 3 after each row and column. The two
// horizontal taps of a row are then 8 adjacent values, and a tap outside the image reads or
// writes the padding: every saturated tap (in [-2, size + 2]) has a cell, the padding of an
// image stays 0 (outside taps read 0 without a test), and gradient scattered into it is dropped.
// The backward scatters one 4-wide read-modify-write per tap instead of four scalar ones spread
// over four planes; with AVX2 or AVX-512, float taps are read as rows of 8 values and transposed in
// registers instead of gathered lane by lane (load_cell_taps).
template <typename scalar_t>
class PixelMajorCells {
 public:
  static constexpr int64_t kGroup = 4, kPadBefore = kTapPadBefore, kPadAfter = kTapPadAfter;

  PixelMajorCells(int64_t channels, int64_t height, int64_t width)
      : channels_(channels), height_(height), width_(width), padded_width_(width + kPadBefore + kPadAfter),
        group_size_((height + kPadBefore + kPadAfter) * padded_width_ * kGroup),
        cells_((channels + kGroup - 1) / kGroup * group_size_) {}

  void clear() { std::fill(cells_.begin(), cells_.end(), scalar_t(0)); }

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
  //! row through a buffer, streamed where `stream_output` (common/streaming_store.h).
  void store_planar(scalar_t* const* planes, bool stream_output) {
    const int64_t pitch = aligned_row_pitch<scalar_t>(width_);
    AlignedBuffer<scalar_t> buffer(kGroup * pitch);
    for (int64_t group = 0; group * kGroup < channels_; ++group) {
      const int64_t in_group = std::min(kGroup, channels_ - group * kGroup);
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
      }
    }
  }

 private:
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

  void clear() { std::fill(values_.begin(), values_.end(), scalar_t(0)); }
  //! The value of pixel (x, y) (may lie in the padding).
  scalar_t* at(int64_t x, int64_t y) { return values_.data() + (y + kPadBefore) * padded_width_ + x + kPadBefore; }
  //! The value of a tap given by its padded index (RowTaps::padded_index).
  scalar_t* at(TapIndex<scalar_t> padded_index) { return values_.data() + padded_index; }
  int64_t row_step() const { return padded_width_; }
  //! Writes the values inside the image into an (H, W) plane, streamed where `stream_output`.
  void store_planar(scalar_t* out, bool stream_output) {
    for (int64_t y = 0; y < height_; ++y) copy_row(at(0, y), width_, out + y * width_, stream_output);
  }

 private:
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

#if defined(CPU_CAPABILITY_AVX2)
// The 4 taps x 4 channels of one channel group for the 8 pixels at u: values[tap][channel]
// (taps 00, 01, 10, 11). Per pixel, its top and bottom tap pairs are 8 adjacent values of the
// cells; an 8 x 8 transpose in registers turns them into one vector per tap and channel.
inline void load_cell_taps(const PixelMajorCells<float>& image, int64_t group, const RowTaps<float>& taps, int64_t u,
                           at::vec::Vectorized<float> (&values)[4][4]) {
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
#elif defined(CPU_CAPABILITY_AVX512)
// The same for the 16 pixels at u: each 512-bit register holds the 8 values of pixel k in its
// low half and of pixel k + 8 in its high half; an 8 x 8 transpose within each half (the AVX2
// one, with the 128-bit lane exchange done by permutex2var) gives one 16-lane vector per tap
// and channel, its lanes in pixel order.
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
inline void load_cell_taps(const PixelMajorCells<float>& image, int64_t group, const RowTaps<float>& taps, int64_t u,
                           at::vec::Vectorized<float> (&values)[4][4]) {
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
#endif

// The four taps of channel group `group` for the vector of pixels at u: values[tap][j] for the
// group's channels j (taps 00, 01, 10, 11; 0 outside the image). From the pixel-major copy of
// the image when there is one (float with AVX2 or AVX-512), else gathered from the planar image: both read
// the same values, so every result is bitwise the same either way.
template <typename scalar_t>
void load_group_taps(const scalar_t* const* image, const PixelMajorCells<scalar_t>* image_cells, const Shape& s,
                     const RowTaps<scalar_t>& taps, const VectorTaps<scalar_t>& t, int64_t u, int64_t group,
                     at::vec::Vectorized<scalar_t> (&values)[4][4]) {
  constexpr int64_t kGroup = PixelMajorCells<scalar_t>::kGroup;
#if defined(CPU_CAPABILITY_AVX2) || defined(CPU_CAPABILITY_AVX512)
  if constexpr (uses_cell_taps<scalar_t>()) {
    if (image_cells) {
      load_cell_taps(*image_cells, group, taps, u, values);
      return;
    }
  }
#endif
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

#if defined(CPU_CAPABILITY_AVX2) || defined(CPU_CAPABILITY_AVX512)
// The warp of a training step samples one group of four channels (image and depth), and each
// gets a gradient. For whole vectors of pixels, sample_row (four channels) and the derivative
// pass of sample_row_backward (four channels, every one with a gradient) take these paths: the
// same arithmetic as their general loops (so bitwise the same results), with the group's taps
// in registers and no gather code beside them. The general loops, for any channel count and for
// rows without some gradient, keep the taps in memory. Measured in-process at 640x192, B*S = 8, 2 threads (three runs each): the forward
// 0.72-0.77x its time, the backward 0.79-0.85x, the training-shaped photometric path 0.89-0.92x.

//! The vector of pixels at u of the four channels' samples into out[0..3] + u.
inline void sample_one_group(const PixelMajorCells<float>& image, const RowTaps<float>& taps, int64_t u,
                             float* const* out, bool stream_output) {
  using Vec = at::vec::Vectorized<float>;
  const VectorWeights<float> t(taps, u);
  const Vec nan(std::numeric_limits<float>::quiet_NaN());
  Vec v[4][4];  // [tap][channel]
  load_cell_taps(image, 0, taps, u, v);
  for (int j = 0; j < 4; ++j) {
    store_output(out[j] + u, Vec::blendv(nan, bilinear_sample(t, v, j), t.finite), stream_output);
  }
}

//! d(loss)/d(u', v') of the vector of pixels at u into grad_u + u, grad_v + u, from the
//! derivatives of the four channels' samples and their gradients grad_rows[0..3] + u.
inline void sample_derivatives_of_one_group(const PixelMajorCells<float>& image, const RowTaps<float>& taps,
                                            int64_t u, const float* const* grad_rows, float* grad_u, float* grad_v) {
  using Vec = at::vec::Vectorized<float>;
  const VectorWeights<float> t(taps, u);
  const Vec zero(0.0f), nan(std::numeric_limits<float>::quiet_NaN());
  Vec v[4][4];  // [tap][channel]
  load_cell_taps(image, 0, taps, u, v);
  Vec gu(zero), gv(zero);
  for (int j = 0; j < 4; ++j) {
    add_sample_derivatives(t, v, j, Vec::loadu(grad_rows[j] + u), gu, gv);
  }
  Vec::blendv(nan, gu * Vec::loadu(&taps.dx[u]), t.finite).store(grad_u + u);
  Vec::blendv(nan, gv * Vec::loadu(&taps.dy[u]), t.finite).store(grad_v + u);
}
#endif

// Samples one row of target pixels from all channels of one source image, a vector of pixels
// at a time (common/bilinear.h: taps outside the image read 0, non-finite samples give NaN; the
// taps come from load_group_taps). `image`: the image's channel planes; `out`: the row of each
// output channel.
template <typename scalar_t>
void sample_row(const scalar_t* const* image, const PixelMajorCells<scalar_t>* image_cells, const Shape& s,
                const RowTaps<scalar_t>& taps, scalar_t* const* out, bool stream_output) {
  using Vec = at::vec::Vectorized<scalar_t>;
  constexpr int64_t kGroup = PixelMajorCells<scalar_t>::kGroup;
  const Vec nan(std::numeric_limits<scalar_t>::quiet_NaN());
  int64_t u_generic = 0;
#if defined(CPU_CAPABILITY_AVX2) || defined(CPU_CAPABILITY_AVX512)
  if constexpr (uses_cell_taps<scalar_t>()) {
    if (image_cells && s.channels == kGroup) {
      for (; u_generic + Vec::size() <= s.width; u_generic += Vec::size()) {
        sample_one_group(*image_cells, taps, u_generic, out, stream_output);
      }
    }
  }
#endif
  for (int64_t u = u_generic; u < s.width; u += Vec::size()) {
    const int count = static_cast<int>(std::min<int64_t>(Vec::size(), s.width - u));
    const VectorTaps<scalar_t> t(taps, u, s.width, s.height);
    for (int64_t group = 0; group * kGroup < s.channels; ++group) {
      Vec v[4][4];  // [tap][channel of the group]
      load_group_taps(image, image_cells, s, taps, t, u, group, v);
      for (int64_t j = 0; j < std::min(kGroup, s.channels - group * kGroup); ++j) {
        const Vec value = bilinear_sample(t, v, j);
        store_output(out[group * kGroup + j] + u, Vec::blendv(nan, value, t.finite), count, stream_output);
      }
    }
  }
}

template <typename scalar_t>
void forward_kernel(at::TensorList src, const at::Tensor& depth, const at::Tensor& camera,
                    const at::Tensor& src_T_tgt, bool border, at::TensorList warped, const at::Tensor& coords,
                    const at::Tensor& z_out, const at::Tensor& valid) {
  const Shape s = shape_of(src, src_T_tgt);
  const auto cameras = load_cameras<scalar_t>(camera);
  const ChannelPlanes<const scalar_t> src_planes(src, src);
  const ChannelPlanes<scalar_t> warped_planes(warped, src);
  const scalar_t* depth_ptr = depth.const_data_ptr<scalar_t>();
  const scalar_t* pose_ptr = src_T_tgt.const_data_ptr<scalar_t>();
  scalar_t* coords_ptr = coords.mutable_data_ptr<scalar_t>();
  scalar_t* z_ptr = z_out.mutable_data_ptr<scalar_t>();
  scalar_t* valid_ptr = valid.mutable_data_ptr<scalar_t>();
  const int64_t plane = s.plane();
  const scalar_t max_u = static_cast<scalar_t>(s.width - 1), max_v = static_cast<scalar_t>(s.height - 1);
  const scalar_t min_depth = static_cast<scalar_t>(kMinSourceZ);

  // Writes of more than kStreamingBytes are streamed (common/streaming_store.h).
  const int64_t output_bytes = (s.channels + 4) * s.batch * plane * static_cast<int64_t>(sizeof(scalar_t));
  const bool stream_output = streams_output<scalar_t>(output_bytes);
  const int64_t pitch = aligned_row_pitch<scalar_t>(s.width);  // of the projection's row buffers

  // Projects, then samples, row v of batch element b (`image`: its channel planes; `out`: buffer
  // for the rows of the output channels; `rows`: 4 rows of width values, the projection's u', v',
  // z, unclamped z, then valid written over the unclamped z).
  const auto warp_row = [&](int64_t b, int64_t v, const scalar_t* const* image,
                            const PixelMajorCells<scalar_t>* image_cells, RowTaps<scalar_t>& row_taps,
                            AlignedBuffer<scalar_t>& rows, std::vector<scalar_t*>& out) {
      const int64_t first = v * s.width;
      const scalar_t* pose = s.per_pixel_pose ? pose_ptr + (b * plane + first) * 12 : pose_ptr + b * 12;
      scalar_t* u_src = rows.data();
      scalar_t* v_src = u_src + pitch;
      scalar_t* z_row = v_src + pitch;
      scalar_t* z_unclamped = z_row + pitch;
      project_row(s.per_pixel_pose, cameras[b], RowRays<scalar_t>(cameras[b], v), pose, depth_ptr + b * plane + first,
                  s.width, u_src, v_src, z_row, z_unclamped);
      compute_row_taps(u_src, v_src, s.width, s.width, s.height, border, row_taps);
      warped_planes.of_row(b, v, out);
      sample_row(image, image_cells, s, row_taps, out.data(), stream_output);
      scalar_t* valid_row = z_unclamped;
      for (int64_t u = 0; u < s.width; ++u) {
        valid_row[u] = static_cast<scalar_t>((z_unclamped[u] > min_depth) & (u_src[u] >= 0) & (u_src[u] <= max_u) &
                                             (v_src[u] >= 0) & (v_src[u] <= max_v));
      }
      copy_row(u_src, s.width, coords_ptr + (b * 2) * plane + first, stream_output);
      copy_row(v_src, s.width, coords_ptr + (b * 2 + 1) * plane + first, stream_output);
      copy_row(z_row, s.width, z_ptr + b * plane + first, stream_output);
      copy_row(valid_row, s.width, valid_ptr + b * plane + first, stream_output);
  };
  // With a pixel-major copy of each image (float, AVX2 or AVX-512), one chunk of work per batch
  // element when there are enough of them to keep every thread busy; else chunks of
  // kRowsPerChunk rows, gathering the taps.
  if (uses_cell_taps<scalar_t>() && s.batch >= at::get_num_threads()) {
    parallel_for_chunks(s.batch, 1, [&](ChunkQueue& images) {
      AlignedBuffer<scalar_t> rows(4 * pitch);
      RowTaps<scalar_t> row_taps(s.width);
      PixelMajorCells<scalar_t> image_cells(s.channels, s.height, s.width);
      std::vector<const scalar_t*> image;
      std::vector<scalar_t*> out;
      for (int64_t b; images.next(b);) {
        src_planes.of_row(b, 0, image);
        image_cells.load_planar(image.data());
        for (int64_t v = 0; v < s.height; ++v) warp_row(b, v, image.data(), &image_cells, row_taps, rows, out);
      }
      stream_fence();
    });
    return;
  }
  parallel_for_chunks(s.batch * s.height, kRowsPerChunk, [&](ChunkQueue& chunks) {
    AlignedBuffer<scalar_t> rows(4 * pitch);
    RowTaps<scalar_t> row_taps(s.width);
    std::vector<const scalar_t*> image;
    std::vector<scalar_t*> out;
    for (int64_t row_begin, row_end; chunks.next(row_begin, row_end);) {
      for (int64_t row = row_begin; row < row_end; ++row) {
        const int64_t b = row / s.height;
        src_planes.of_row(b, 0, image);
        warp_row(b, row % s.height, image.data(), nullptr, row_taps, rows, out);
      }
    }
    stream_fence();
  });
}

// Backward of sample_row for one row: scatters grad_warped into the image's gradient (when
// asked for) and writes d(loss)/d(u', v') from the bilinear sample into grad_u / grad_v. The
// taps of a vector of pixels are gathered at once; the scatter goes lane by lane (lanes may hit
// the same source pixel), in a fixed order, so the result does not depend on the thread count.
// `image`: the image's channel planes; `grad_rows`: the row of grad_warped of each channel
// (nullptr: zeros); the gradient of the channels `grad_channels` goes, in that order, into
// `grad_image` (groups of four) and, for a last channel alone, `grad_last`.
template <typename scalar_t>
void sample_row_backward(const scalar_t* const* image, const PixelMajorCells<scalar_t>* image_cells,
                         const scalar_t* const* grad_rows, PixelMajorCells<scalar_t>* grad_image,
                         PaddedPlane<scalar_t>* grad_last, const std::vector<int64_t>& grad_channels, const Shape& s,
                         const RowTaps<scalar_t>& taps, bool need_geometry, scalar_t* grad_u, scalar_t* grad_v) {
  using Vec = at::vec::Vectorized<scalar_t>;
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
      load_group_taps(image, image_cells, s, taps, t, u, group, v);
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
#if defined(CPU_CAPABILITY_AVX2) || defined(CPU_CAPABILITY_AVX512)
  if constexpr (uses_cell_taps<scalar_t>()) {
    const bool every_gradient =
        std::all_of(grad_rows, grad_rows + s.channels, [](const scalar_t* row) { return row != nullptr; });
    if (need_geometry && image_cells && s.channels == kGroup && every_gradient) {
      for (; u_generic + kLanes <= width; u_generic += kLanes) {
        sample_derivatives_of_one_group(*image_cells, taps, u_generic, grad_rows, grad_u, grad_v);
      }
    }
  }
#endif
  for (int64_t u = u_generic; need_geometry && u < width; u += kLanes) derivatives(u);
  for (int64_t u = 0; (grad_image || grad_last) && u < width; u += kLanes) scatter(u);
}

// The chain rule of the backward pass for whole vectors of a row with a global pose: from
// d(loss)/d(u', v') and d(loss)/dz back to depth (written) and to the pose (summed into
// row_sum: 12 vector accumulators, then their lanes in order, in double). Same arithmetic as the
// per-pixel code in backward_kernel, which handles the remaining pixels. Returns how many
// pixels it handled.
template <typename scalar_t>
int64_t chain_rule_row_global_pose(const Camera<scalar_t>& camera, const RowRays<scalar_t>& rays,
                                   const scalar_t* pose, const scalar_t* depth, const scalar_t* grad_u,
                                   const scalar_t* grad_v, const scalar_t* u_src, const scalar_t* v_src,
                                   const scalar_t* z_clamped, const scalar_t* z_unclamped, const scalar_t* grad_z,
                                   int64_t width, scalar_t* grad_depth, bool stream_output, double* row_sum) {
  using Vec = at::vec::Vectorized<scalar_t>;
  constexpr int64_t kLanes = Vec::size();
  const Vec zero(scalar_t(0)), one(scalar_t(1)), min_depth(static_cast<scalar_t>(kMinSourceZ));
  Vec k[6], T[12], step[3], base[3], sums[12];
  for (int i = 0; i < 6; ++i) k[i] = Vec(camera.k[i]);
  for (int i = 0; i < 12; ++i) {
    T[i] = Vec(pose[i]);
    sums[i] = zero;
  }
  for (int i = 0; i < 3; ++i) {
    step[i] = Vec(rays.step[i]);
    base[i] = Vec(rays.base[i]);
  }
  const Vec lane_offsets = Vec::arange(scalar_t(0), scalar_t(1));
  int64_t u = 0;
  for (; u + kLanes <= width; u += kLanes) {
    const Vec gu = Vec::loadu(grad_u + u), gv = Vec::loadu(grad_v + u);
    const Vec inv_z = one / Vec::loadu(z_clamped + u);
    const Vec grad_px = gu * inv_z, grad_py = gv * inv_z;
    const Vec incoming_z = grad_z ? Vec::loadu(grad_z + u) : zero;
    const Vec passes_clamp = Vec::loadu(z_unclamped + u) >= min_depth;
    const Vec grad_zc =
        Vec::blendv(zero, incoming_z - (gu * Vec::loadu(u_src + u) + gv * Vec::loadu(v_src + u)) * inv_z, passes_clamp);
    const Vec g[3] = {k[0] * grad_px + k[3] * grad_py, k[1] * grad_px + k[4] * grad_py,
                      k[2] * grad_px + k[5] * grad_py + grad_zc};
    const Vec pu = Vec(static_cast<scalar_t>(u)) + lane_offsets, d = Vec::loadu(depth + u);
    const Vec ray[3] = {step[0] * pu + base[0], step[1] * pu + base[1], step[2] * pu + base[2]};
    if (grad_depth) {
      const Vec value = (T[0] * g[0] + T[4] * g[1] + T[8] * g[2]) * ray[0] +
                        (T[1] * g[0] + T[5] * g[1] + T[9] * g[2]) * ray[1] +
                        (T[2] * g[0] + T[6] * g[1] + T[10] * g[2]) * ray[2];
      store_output(grad_depth + u, value, stream_output);
    }
    if (row_sum) {
      const Vec point[3] = {d * ray[0], d * ray[1], d * ray[2]};
      for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) sums[4 * i + j] = sums[4 * i + j] + g[i] * point[j];
        sums[4 * i + 3] = sums[4 * i + 3] + g[i];
      }
    }
  }
  if (row_sum) {
    for (int i = 0; i < 12; ++i) {
      scalar_t lanes[kLanes];
      sums[i].store(lanes);
      for (int64_t lane = 0; lane < kLanes; ++lane) row_sum[i] += static_cast<double>(lanes[lane]);
    }
  }
  return u;
}

template <typename scalar_t>
void backward_kernel(at::TensorList grad_warped, const at::Tensor& grad_coords, const at::Tensor& grad_z,
                     at::TensorList src, const at::Tensor& depth, const at::Tensor& camera,
                     const at::Tensor& src_T_tgt, bool border, at::TensorList grad_src,
                     const at::Tensor& grad_depth, const at::Tensor& grad_pose) {
  const Shape s = shape_of(src, src_T_tgt);
  const auto cameras = load_cameras<scalar_t>(camera);
  const int64_t plane = s.plane();
  const ChannelPlanes<const scalar_t> src_planes(src, src), grad_warped_planes(grad_warped, src);
  const ChannelPlanes<scalar_t> grad_src_planes(grad_src, src);
  const scalar_t* depth_ptr = depth.const_data_ptr<scalar_t>();
  const scalar_t* pose_ptr = src_T_tgt.const_data_ptr<scalar_t>();
  // Empty output gradients are zeros: their terms are skipped.
  // grad_coords as two planes, grad_z as one (rows read in place, as grad_warped's).
  const ChannelPlanes<const scalar_t> grad_coords_planes({grad_coords}, {2}), grad_z_planes({grad_z}, {1});
  const bool has_grad_warped = grad_warped_planes.any(), has_grad_coords = grad_coords_planes.any();
  // The channels whose gradient is asked for (the channels of the parts with a defined grad_src).
  std::vector<int64_t> grad_channels;
  for (int64_t c = 0; c < s.channels; ++c) {
    if (grad_src_planes.first[c] != nullptr) grad_channels.push_back(c);
  }
  const bool need_src = !grad_channels.empty(), need_depth = grad_depth.defined(), need_pose = grad_pose.defined();
  const bool need_geometry = need_depth || need_pose;
  const bool global_pose = need_pose && !s.per_pixel_pose;
  scalar_t* grad_depth_ptr = need_depth ? grad_depth.mutable_data_ptr<scalar_t>() : nullptr;
  scalar_t* grad_pose_ptr = need_pose ? grad_pose.mutable_data_ptr<scalar_t>() : nullptr;
  const scalar_t min_depth = static_cast<scalar_t>(kMinSourceZ);
  std::vector<double> row_sums(global_pose ? s.batch * s.height * 12 : 0, 0.0);
  // The gradients written (src's asked-for channels and depth) are streamed from kStreamingBytes on.
  const int64_t gradient_planes = static_cast<int64_t>(grad_channels.size()) + (need_depth ? 1 : 0);
  const bool stream_output = streams_output<scalar_t>(gradient_planes * s.batch * plane * int64_t(sizeof(scalar_t)));

  parallel_for_chunks(s.batch, 1, [&](ChunkQueue& images) {
    const int64_t pitch = aligned_row_pitch<scalar_t>(s.width);
    AlignedBuffer<scalar_t> buffers(6 * pitch);
    scalar_t* u_src = buffers.data();
    scalar_t* v_src = u_src + pitch;
    scalar_t* z_clamped = v_src + pitch;
    scalar_t* z_unclamped = z_clamped + pitch;
    scalar_t* grad_u = z_unclamped + pitch;
    scalar_t* grad_v = grad_u + pitch;
    RowTaps<scalar_t> row_taps(s.width);
    // Groups of four channels pixel-major, and a last channel alone planar (its group would be
    // three quarters zeros).
    std::optional<PixelMajorCells<scalar_t>> grad_cells, image_cells;
    std::optional<PaddedPlane<scalar_t>> grad_last;
    const int64_t grouped = static_cast<int64_t>(grad_channels.size()) -
                            (grad_channels.size() % PixelMajorCells<scalar_t>::kGroup == 1 ? 1 : 0);
    if (grouped > 0) grad_cells.emplace(grouped, s.height, s.width);
    if (grouped < static_cast<int64_t>(grad_channels.size())) grad_last.emplace(s.height, s.width);
    const bool read_cells = uses_cell_taps<scalar_t>() && need_geometry && has_grad_warped;
    if (read_cells) image_cells.emplace(s.channels, s.height, s.width);
    std::vector<const scalar_t*> image, grad_rows;
    std::vector<scalar_t*> grad_image_out, grad_out;
    for (int64_t b; images.next(b);) {
      const Camera<scalar_t>& cam = cameras[b];
      src_planes.of_row(b, 0, image);
      if (grad_cells) grad_cells->clear();
      if (grad_last) grad_last->clear();
      if (read_cells) image_cells->load_planar(image.data());
      for (int64_t v = 0; v < s.height; ++v) {
        const int64_t first = v * s.width;
        const RowRays<scalar_t> rays(cam, v);
        const scalar_t* pose = s.per_pixel_pose ? pose_ptr + (b * plane + first) * 12 : pose_ptr + b * 12;
        const scalar_t* depth_row = depth_ptr + b * plane + first;
        project_row(s.per_pixel_pose, cam, rays, pose, depth_row, s.width, u_src, v_src, z_clamped, z_unclamped);

        // Bilinear taps: scatter into the source and d(loss)/d(u', v') from the sample.
        compute_row_taps(u_src, v_src, s.width, s.width, s.height, border, row_taps);
        if (!has_grad_warped) {
          std::fill(grad_u, grad_u + s.width, scalar_t(0));
          std::fill(grad_v, grad_v + s.width, scalar_t(0));
        }
        if (has_grad_warped) {
          grad_warped_planes.of_row(b, v, grad_rows);
          sample_row_backward(image.data(), read_cells ? &*image_cells : nullptr, grad_rows.data(),
                              grad_cells ? &*grad_cells : nullptr, grad_last ? &*grad_last : nullptr, grad_channels, s,
                              row_taps, need_geometry, grad_u, grad_v);
        }
        if (!need_geometry) continue;

        // Chain rule from (u', v') and z back to depth and pose:
        // (u', v') = P_xy / z with P = K X', z = max(X'_z, 1e-3), X' = R X + t, X = depth K^-1 p.
        const scalar_t* k = cam.k;
        if (has_grad_coords) {
          const scalar_t* gc_u = grad_coords_planes.row(b, 0, v);
          const scalar_t* gc_v = grad_coords_planes.row(b, 1, v);
          for (int64_t u = 0; u < s.width; ++u) {
            grad_u[u] += gc_u[u];
            grad_v[u] += gc_v[u];
          }
        }
        const scalar_t* gz_row = grad_z_planes.row(b, 0, v);
        double* row_sum = global_pose ? row_sums.data() + (b * s.height + v) * 12 : nullptr;
        const auto pixel = [&](int64_t u) {
          const scalar_t gu = grad_u[u], gv = grad_v[u];
          const scalar_t inv_z = scalar_t(1) / z_clamped[u];
          const scalar_t grad_px = gu * inv_z, grad_py = gv * inv_z;
          // torch.clamp passes the gradient where the input is >= the bound (a NaN z makes
          // everything NaN through inv_z already).
          const scalar_t grad_zc = z_unclamped[u] >= min_depth
                                       ? (gz_row ? gz_row[u] : scalar_t(0)) - (gu * u_src[u] + gv * v_src[u]) * inv_z
                                       : scalar_t(0);
          const scalar_t g0 = k[0] * grad_px + k[3] * grad_py;
          const scalar_t g1 = k[1] * grad_px + k[4] * grad_py;
          const scalar_t g2 = k[2] * grad_px + k[5] * grad_py + grad_zc;
          const scalar_t pu = static_cast<scalar_t>(u), d = depth_row[u];
          const scalar_t ray0 = rays.step[0] * pu + rays.base[0];
          const scalar_t ray1 = rays.step[1] * pu + rays.base[1];
          const scalar_t ray2 = rays.step[2] * pu + rays.base[2];
          const scalar_t* T = s.per_pixel_pose ? pose + 12 * u : pose;
          if (need_depth) {
            // d/d(depth) = (R^T g) . K^-1 p
            grad_depth_ptr[b * plane + first + u] = (T[0] * g0 + T[4] * g1 + T[8] * g2) * ray0 +
                                                    (T[1] * g0 + T[5] * g1 + T[9] * g2) * ray1 +
                                                    (T[2] * g0 + T[6] * g1 + T[10] * g2) * ray2;
          }
          if (!need_pose) return;
          const scalar_t point[3] = {d * ray0, d * ray1, d * ray2};
          const scalar_t grad_point_src[3] = {g0, g1, g2};
          if (s.per_pixel_pose) {
            scalar_t* out = grad_pose_ptr + (b * plane + first + u) * 12;
            for (int i = 0; i < 3; ++i) {
              for (int j = 0; j < 3; ++j) out[4 * i + j] = grad_point_src[i] * point[j];
              out[4 * i + 3] = grad_point_src[i];
            }
          } else {
            for (int i = 0; i < 3; ++i) {
              for (int j = 0; j < 3; ++j) row_sum[4 * i + j] += static_cast<double>(grad_point_src[i] * point[j]);
              row_sum[4 * i + 3] += static_cast<double>(grad_point_src[i]);
            }
          }
        };
        int64_t u = 0;
        if (!s.per_pixel_pose) {
          u = chain_rule_row_global_pose(cam, rays, pose, depth_row, grad_u, grad_v, u_src, v_src, z_clamped,
                                         z_unclamped, gz_row, s.width,
                                         need_depth ? grad_depth_ptr + b * plane + first : nullptr, stream_output,
                                         row_sum);
        }
        for (; u < s.width; ++u) pixel(u);
      }
      if (need_src) {
        grad_src_planes.of_row(b, 0, grad_image_out);
        grad_out.clear();
        for (const int64_t c : grad_channels) grad_out.push_back(grad_image_out[c]);
        if (grad_cells) grad_cells->store_planar(grad_out.data(), stream_output);
        if (grad_last) grad_last->store_planar(grad_out.back(), stream_output);
      }
    }
    stream_fence();
  });

  if (global_pose) {
    for (int64_t b = 0; b < s.batch; ++b) {
      double total[12] = {0};
      for (int64_t v = 0; v < s.height; ++v) {
        const double* row_sum = row_sums.data() + (b * s.height + v) * 12;
        for (int i = 0; i < 12; ++i) total[i] += row_sum[i];
      }
      for (int i = 0; i < 12; ++i) grad_pose_ptr[b * 12 + i] = static_cast<scalar_t>(total[i]);
    }
  }
}

void warp_forward(at::TensorList src, const at::Tensor& depth, const at::Tensor& camera,
                  const at::Tensor& src_T_tgt, bool border, at::TensorList warped, const at::Tensor& coords,
                  const at::Tensor& z, const at::Tensor& valid) {
  AT_DISPATCH_FLOATING_TYPES(depth.scalar_type(), "asanet::inverse_warp", [&] {
    forward_kernel<scalar_t>(src, depth, camera, src_T_tgt, border, warped, coords, z, valid);
  });
}

void warp_backward(at::TensorList grad_warped, const at::Tensor& grad_coords, const at::Tensor& grad_z,
                   at::TensorList src, const at::Tensor& depth, const at::Tensor& camera,
                   const at::Tensor& src_T_tgt, bool border, at::TensorList grad_src,
                   const at::Tensor& grad_depth, const at::Tensor& grad_src_T_tgt) {
  AT_DISPATCH_FLOATING_TYPES(depth.scalar_type(), "asanet::inverse_warp_backward", [&] {
    backward_kernel<scalar_t>(grad_warped, grad_coords, grad_z, src, depth, camera, src_T_tgt, border, grad_src,
                              grad_depth, grad_src_T_tgt);
  });
}

}  // namespace

WarpKernels warp_kernels() { return {&warp_forward, &warp_backward}; }

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu
