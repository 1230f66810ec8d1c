// inverse_warp on the CPU (docs/operators.md#inverse_warp, paper eq. 1-2): the forward and the
// hand-written backward, built once per CPU capability (see inverse_warp_kernels.h); everything
// lives in the namespace named by CPU_CAPABILITY.
//
// Each image row is processed in steps over structure-of-arrays row buffers: the projection of
// the whole row (inverse_warp_geometry.h), the taps of the row (common/bilinear.h), then the
// sampling of a vector of pixels at a time (inverse_warp_sampling.h). The taps are gathered from
// the planar image or, for float with AVX2 or AVX-512, read from a pixel-major copy of it
// (inverse_warp_cells.h). The backward goes over each row twice, first for the derivatives of
// the samples (the taps again), then to scatter into a pixel-major copy of the image's gradient
// (one 4-wide update per tap, lane by lane: lanes may hit the same source pixel), converted to
// planar at the end; then it applies the chain rule to depth and pose (inverse_warp_geometry.h).
// For inverse_warp_geometric the forward also computes the geometric error of each row from its
// z and sampled depth (the last channel), and writes neither coords, z nor valid; the backward
// first turns the error's gradient into those of z and of the sampled depth, in scratch rows
// (fold_geometric_error; geometric_error_rows.h has the formulas, shared with geometric_error).
//
// In this file: the layout of the tensors' channel planes (ChannelPlanes), the forward
// (WarpForward), the backward (WarpBackward) and the kernel table (warp_kernels).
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
#include <optional>
#include <type_traits>
#include <vector>

#include "common/aligned_buffer.h"
#include "common/bilinear.h"
#include "common/chunk_queue.h"
#include "common/streaming_store.h"
#include "cpu/vectorized/geometric_error_rows.h"
#include "cpu/vectorized/inverse_warp_cells.h"
#include "cpu/vectorized/inverse_warp_geometry.h"
#include "cpu/vectorized/inverse_warp_sampling.h"

namespace asanet::cpu {
namespace CPU_CAPABILITY {
namespace {

//! Rows per chunk of parallel work (common/chunk_queue.h) where the forward goes by rows.
constexpr int64_t kRowsPerChunk = 8;

//! Data of an optional output, or nullptr for an undefined tensor (an output not asked for).
template <typename T>
T* data_or_null(const at::Tensor& tensor) {
  return tensor.defined() ? tensor.mutable_data_ptr<T>() : nullptr;
}

//! The shape of the image that src's parts make together: their channels one after the other.
inline Shape shape_of(at::TensorList src, const at::Tensor& src_T_tgt) {
  int64_t channels = 0;
  for (const at::Tensor& part : src) channels += part.size(1);
  return {src[0].size(0), channels, src[0].size(2), src[0].size(3), src_T_tgt.dim() == 5};
}

//! The channel count of each part of src.
inline std::vector<int64_t> part_channels(at::TensorList src) {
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

//! The forward of one call: projects, then samples, every row of every image.
template <typename scalar_t>
class WarpForward {
 public:
  WarpForward(at::TensorList src, const at::Tensor& depth, const at::Tensor& camera, const at::Tensor& src_T_tgt,
              bool border, at::TensorList warped, const at::Tensor& coords, const at::Tensor& z_out,
              const at::Tensor& valid, const at::Tensor& geometric_error)
      : s(shape_of(src, src_T_tgt)), cameras(load_cameras<scalar_t>(camera)), src_planes(src, src),
        warped_planes(warped, src), depth_ptr(depth.const_data_ptr<scalar_t>()),
        pose_ptr(src_T_tgt.const_data_ptr<scalar_t>()), coords_ptr(data_or_null<scalar_t>(coords)),
        z_ptr(data_or_null<scalar_t>(z_out)), valid_ptr(data_or_null<scalar_t>(valid)),
        error_ptr(data_or_null<scalar_t>(geometric_error)), border(border),
        // Writes of more than kStreamingBytes are streamed (common/streaming_store.h).
        stream_output(streams_output<scalar_t>(
            (s.channels + (coords_ptr ? 2 : 0) + (z_ptr != nullptr) + (valid_ptr != nullptr) + (error_ptr != nullptr)) *
            s.batch * s.plane() * static_cast<int64_t>(sizeof(scalar_t)))) {}

  //! With a pixel-major copy of each image (float, AVX2 or AVX-512), one chunk of work per batch
  //! element when there are enough of them to keep every thread busy; else chunks of
  //! kRowsPerChunk rows, gathering the taps.
  void run() const {
    if (uses_cell_taps<scalar_t>() && s.batch >= at::get_num_threads()) {
      parallel_for_chunks(s.batch, 1, [&](ChunkQueue& images) {
        Scratch scratch(s);
        PixelMajorCells<scalar_t> image_cells(s.channels, s.height, s.width, CellContents::kImage);
        for (int64_t b; images.next(b);) {
          src_planes.of_row(b, 0, scratch.image);
          image_cells.load_planar(scratch.image.data());
          for (int64_t v = 0; v < s.height; ++v) warp_row(b, v, &image_cells, scratch);
        }
        stream_fence();
      });
      return;
    }
    parallel_for_chunks(s.batch * s.height, kRowsPerChunk, [&](ChunkQueue& chunks) {
      Scratch scratch(s);
      for (int64_t row_begin, row_end; chunks.next(row_begin, row_end);) {
        for (int64_t row = row_begin; row < row_end; ++row) {
          const int64_t b = row / s.height;
          src_planes.of_row(b, 0, scratch.image);
          warp_row(b, row % s.height, nullptr, scratch);
        }
      }
      stream_fence();
    });
  }

 private:
  //! A thread's buffers: the projection's rows (valid is written over the unclamped z), the
  //! taps, the image's channel planes and the rows of the output channels.
  struct Scratch {
    explicit Scratch(const Shape& s) : rows(s.width, false), row_taps(s.width) {}
    ProjectionRows<scalar_t> rows;
    RowTaps<scalar_t> row_taps;
    std::vector<const scalar_t*> image;
    std::vector<scalar_t*> out;
  };

  //! Projects, then samples, row v of batch element b (its channel planes in scratch.image).
  void warp_row(int64_t b, int64_t v, const PixelMajorCells<scalar_t>* image_cells, Scratch& scratch) const {
    const int64_t plane = s.plane(), first = v * s.width;
    const scalar_t* pose = s.per_pixel_pose ? pose_ptr + (b * plane + first) * 12 : pose_ptr + b * 12;
    ProjectionRows<scalar_t>& rows = scratch.rows;
    project_row(s, cameras[b], RowRays<scalar_t>(cameras[b], v), pose, depth_ptr + b * plane + first, rows);
    compute_row_taps(rows.u_src, rows.v_src, s.width, s.width, s.height, border, scratch.row_taps);
    warped_planes.of_row(b, v, scratch.out);
    // The geometric error reads the sampled depth back: then the samples stay in the cache.
    sample_row(SourceImage<scalar_t>{scratch.image.data(), image_cells}, s, scratch.row_taps, scratch.out.data(),
               stream_output && error_ptr == nullptr);
    if (error_ptr) geometric_error_run(rows.z_clamped, scratch.out.back(), s.width, error_ptr + b * plane + first);
    if (coords_ptr) {
      copy_row(rows.u_src, s.width, coords_ptr + (b * 2) * plane + first, stream_output);
      copy_row(rows.v_src, s.width, coords_ptr + (b * 2 + 1) * plane + first, stream_output);
    }
    if (z_ptr) copy_row(rows.z_clamped, s.width, z_ptr + b * plane + first, stream_output);
    if (valid_ptr) write_valid_row(rows, valid_ptr + b * plane + first);
  }

  //! valid of one row (written over the unclamped z, which the row needs no more).
  void write_valid_row(ProjectionRows<scalar_t>& rows, scalar_t* out) const {
    const scalar_t max_u = static_cast<scalar_t>(s.width - 1), max_v = static_cast<scalar_t>(s.height - 1);
    const scalar_t min_depth = static_cast<scalar_t>(kMinSourceZ);
    const scalar_t* u_src = rows.u_src;
    const scalar_t* v_src = rows.v_src;
    const scalar_t* z_unclamped = rows.z_unclamped;
    scalar_t* valid_row = rows.z_unclamped;
    for (int64_t u = 0; u < s.width; ++u) {
      valid_row[u] = static_cast<scalar_t>((z_unclamped[u] > min_depth) & (u_src[u] >= 0) & (u_src[u] <= max_u) &
                                           (v_src[u] >= 0) & (v_src[u] <= max_v));
    }
    copy_row(valid_row, s.width, out, stream_output);
  }

  const Shape s;
  const std::vector<Camera<scalar_t>> cameras;
  const ChannelPlanes<const scalar_t> src_planes;
  const ChannelPlanes<scalar_t> warped_planes;
  const scalar_t* depth_ptr;
  const scalar_t* pose_ptr;
  scalar_t* coords_ptr;  // each nullptr where not asked for
  scalar_t* z_ptr;
  scalar_t* valid_ptr;
  scalar_t* error_ptr;
  const bool border, stream_output;
};

//! The backward of one call: scatters grad_warped into grad_src and applies the chain rule to
//! depth and pose, image by image.
template <typename scalar_t>
class WarpBackward {
 public:
  WarpBackward(at::TensorList grad_warped, const at::Tensor& grad_coords, const at::Tensor& grad_z,
               const at::Tensor& grad_error, const at::Tensor& sampled_depth, at::TensorList src,
               const at::Tensor& depth, const at::Tensor& camera, const at::Tensor& src_T_tgt, bool border,
               at::TensorList grad_src, const at::Tensor& grad_depth, const at::Tensor& grad_pose)
      : s(shape_of(src, src_T_tgt)), cameras(load_cameras<scalar_t>(camera)), src_planes(src, src),
        grad_warped_planes(grad_warped, src), grad_src_planes(grad_src, src),
        // grad_coords as two planes, grad_z, grad_error and sampled_depth as one each (rows read
        // in place, as grad_warped's).
        grad_coords_planes({grad_coords}, {2}), grad_z_planes({grad_z}, {1}), grad_error_planes({grad_error}, {1}),
        sampled_depth_planes({sampled_depth}, {1}),
        depth_ptr(depth.const_data_ptr<scalar_t>()), pose_ptr(src_T_tgt.const_data_ptr<scalar_t>()),
        grad_depth_ptr(grad_depth.defined() ? grad_depth.mutable_data_ptr<scalar_t>() : nullptr),
        grad_pose_ptr(grad_pose.defined() ? grad_pose.mutable_data_ptr<scalar_t>() : nullptr), border(border) {
    // Empty output gradients are zeros: their terms are skipped. The geometric error's gradient
    // reaches the samples through the last channel (fold_geometric_error).
    has_grad_error = grad_error_planes.any();
    has_grad_warped = grad_warped_planes.any() || has_grad_error;
    has_grad_coords = grad_coords_planes.any();
    // The channels whose gradient is asked for (the channels of the parts with a defined grad_src).
    for (int64_t c = 0; c < s.channels; ++c) {
      if (grad_src_planes.first[c] != nullptr) grad_channels.push_back(c);
    }
    need_geometry = grad_depth_ptr != nullptr || grad_pose_ptr != nullptr;
    global_pose = grad_pose_ptr != nullptr && !s.per_pixel_pose;
    row_sums.assign(global_pose ? s.batch * s.height * 12 : 0, 0.0);
    // The gradients written (src's asked-for channels and depth) are streamed from kStreamingBytes on.
    const int64_t gradient_planes = static_cast<int64_t>(grad_channels.size()) + (grad_depth_ptr ? 1 : 0);
    stream_output = streams_output<scalar_t>(gradient_planes * s.batch * s.plane() * int64_t(sizeof(scalar_t)));
  }

  void run() {
    parallel_for_chunks(s.batch, 1, [&](ChunkQueue& images) {
      Scratch scratch(*this);
      for (int64_t b; images.next(b);) image(b, scratch);
      stream_fence();
    });
    if (global_pose) sum_pose_gradients();
  }

 private:
  //! A thread's buffers: the projection's rows, the taps, the pixel-major copies of the image
  //! (where its taps are read there) and of its gradient (groups of four channels, and a last
  //! channel alone planar: its group would be three quarters zeros), and the rows of the planes.
  struct Scratch {
    explicit Scratch(const WarpBackward& backward) : rows(backward.s.width, true), row_taps(backward.s.width) {
      const Shape& s = backward.s;
      const int64_t grad_count = static_cast<int64_t>(backward.grad_channels.size());
      const int64_t grouped = grad_count - (grad_count % PixelMajorCells<scalar_t>::kGroup == 1 ? 1 : 0);
      if (grouped > 0) grad_cells.emplace(grouped, s.height, s.width, CellContents::kGradient);
      if (grouped < grad_count) grad_last.emplace(s.height, s.width);
      read_cells = uses_cell_taps<scalar_t>() && backward.need_geometry && backward.has_grad_warped;
      if (read_cells) image_cells.emplace(s.channels, s.height, s.width, CellContents::kImage);
      if (backward.has_grad_error) error_rows.emplace(2 * aligned_row_pitch<scalar_t>(s.width));
    }
    ProjectionRows<scalar_t> rows;
    RowTaps<scalar_t> row_taps;
    std::optional<PixelMajorCells<scalar_t>> grad_cells, image_cells;
    std::optional<PaddedPlane<scalar_t>> grad_last;
    std::optional<AlignedBuffer<scalar_t>> error_rows;  // fold_geometric_error's two rows
    bool read_cells;
    std::vector<const scalar_t*> image, grad_rows;
    std::vector<scalar_t*> grad_image_out, grad_out;
  };

  //! The backward of batch element b: every row, then its image's gradient written out.
  void image(int64_t b, Scratch& scratch) {
    // The gradient's cells are zeros here: new, or left so by the last image's move_to_planar.
    src_planes.of_row(b, 0, scratch.image);
    if (scratch.read_cells) scratch.image_cells->load_planar(scratch.image.data());
    for (int64_t v = 0; v < s.height; ++v) row(b, v, scratch);
    if (grad_channels.empty()) return;
    grad_src_planes.of_row(b, 0, scratch.grad_image_out);
    scratch.grad_out.clear();
    for (const int64_t c : grad_channels) scratch.grad_out.push_back(scratch.grad_image_out[c]);
    if (scratch.grad_cells) scratch.grad_cells->move_to_planar(scratch.grad_out.data(), stream_output);
    if (scratch.grad_last) scratch.grad_last->move_to_planar(scratch.grad_out.back(), stream_output);
  }

  //! Row v of batch element b: the scatter into the image's gradient and d(loss)/d(u', v') from
  //! the sample, then the chain rule back to depth and pose.
  void row(int64_t b, int64_t v, Scratch& scratch) {
    const int64_t plane = s.plane(), first = v * s.width;
    const Camera<scalar_t>& camera = cameras[b];
    const RowRays<scalar_t> rays(camera, v);
    const scalar_t* pose = s.per_pixel_pose ? pose_ptr + (b * plane + first) * 12 : pose_ptr + b * 12;
    const scalar_t* depth_row = depth_ptr + b * plane + first;
    ProjectionRows<scalar_t>& rows = scratch.rows;
    project_row(s, camera, rays, pose, depth_row, rows);

    // Bilinear taps: scatter into the source and d(loss)/d(u', v') from the sample.
    compute_row_taps(rows.u_src, rows.v_src, s.width, s.width, s.height, border, scratch.row_taps);
    if (!has_grad_warped) {
      std::fill(rows.grad_u, rows.grad_u + s.width, scalar_t(0));
      std::fill(rows.grad_v, rows.grad_v + s.width, scalar_t(0));
    }
    const scalar_t* grad_z_row = grad_z_planes.row(b, 0, v);
    if (has_grad_warped) {
      grad_warped_planes.of_row(b, v, scratch.grad_rows);
      if (has_grad_error) grad_z_row = fold_geometric_error(b, v, scratch);
      const SourceImage<scalar_t> image{scratch.image.data(), scratch.read_cells ? &*scratch.image_cells : nullptr};
      const SampleGradients<scalar_t> gradients{scratch.grad_rows.data(),
                                                scratch.grad_cells ? &*scratch.grad_cells : nullptr,
                                                scratch.grad_last ? &*scratch.grad_last : nullptr, grad_channels};
      sample_row_backward(image, gradients, s, scratch.row_taps, need_geometry, rows.grad_u, rows.grad_v);
    }
    if (!need_geometry) return;

    if (has_grad_coords) {
      const scalar_t* gc_u = grad_coords_planes.row(b, 0, v);
      const scalar_t* gc_v = grad_coords_planes.row(b, 1, v);
      for (int64_t u = 0; u < s.width; ++u) {
        rows.grad_u[u] += gc_u[u];
        rows.grad_v[u] += gc_v[u];
      }
    }
    const bool per_pixel_pose_gradient = grad_pose_ptr != nullptr && s.per_pixel_pose;
    chain_rule_row(ChainRuleRow<scalar_t>{
        camera, rays, rows, depth_row, pose, grad_z_row, s.width, s.per_pixel_pose,
        grad_depth_ptr ? grad_depth_ptr + b * plane + first : nullptr,
        per_pixel_pose_gradient ? grad_pose_ptr + (b * plane + first) * 12 : nullptr,
        global_pose ? row_sums.data() + (b * s.height + v) * 12 : nullptr, stream_output});
  }

  //! The geometric error's gradient at row v of batch element b as gradients of z and of the
  //! sampled depth (the last channel), in scratch rows (geometric_error_rows.h: bitwise what the
  //! geometric_error op's backward gives), each added to the gradient z or the sampled depth gets
  //! otherwise, where it gets one; scratch.grad_rows' last row then points to the sampled depth's.
  //! Returns the row of z's gradient.
  const scalar_t* fold_geometric_error(int64_t b, int64_t v, Scratch& scratch) const {
    scalar_t* grad_sampled = scratch.error_rows->data();
    scalar_t* grad_z = grad_sampled + aligned_row_pitch<scalar_t>(s.width);
    geometric_error_backward_run<scalar_t, true, true>(grad_error_planes.row(b, 0, v), scratch.rows.z_clamped,
                                                       sampled_depth_planes.row(b, 0, v), s.width, grad_z,
                                                       grad_sampled, false);
    const scalar_t*& grad_last_channel = scratch.grad_rows.back();
    if (grad_last_channel) {
      for (int64_t u = 0; u < s.width; ++u) grad_sampled[u] += grad_last_channel[u];
    }
    grad_last_channel = grad_sampled;
    if (const scalar_t* other = grad_z_planes.row(b, 0, v)) {
      for (int64_t u = 0; u < s.width; ++u) grad_z[u] += other[u];
    }
    return grad_z;
  }

  //! A global pose's gradient: the row sums of each batch element, in row order.
  void sum_pose_gradients() {
    for (int64_t b = 0; b < s.batch; ++b) {
      double total[12] = {0};
      for (int64_t v = 0; v < s.height; ++v) {
        const double* row_sum = row_sums.data() + (b * s.height + v) * 12;
        for (int i = 0; i < 12; ++i) total[i] += row_sum[i];
      }
      for (int i = 0; i < 12; ++i) grad_pose_ptr[b * 12 + i] = static_cast<scalar_t>(total[i]);
    }
  }

  const Shape s;
  const std::vector<Camera<scalar_t>> cameras;
  const ChannelPlanes<const scalar_t> src_planes, grad_warped_planes;
  const ChannelPlanes<scalar_t> grad_src_planes;
  const ChannelPlanes<const scalar_t> grad_coords_planes, grad_z_planes, grad_error_planes, sampled_depth_planes;
  const scalar_t* depth_ptr;
  const scalar_t* pose_ptr;
  scalar_t* grad_depth_ptr;  // nullptr: not asked for
  scalar_t* grad_pose_ptr;   // nullptr: not asked for
  const bool border;
  bool has_grad_error, has_grad_warped, has_grad_coords, need_geometry, global_pose, stream_output;
  std::vector<int64_t> grad_channels;  // the channels of src whose gradient is asked for
  std::vector<double> row_sums;        // a global pose's gradient, per row (12 values a row)
};

void warp_forward(at::TensorList src, const at::Tensor& depth, const at::Tensor& camera,
                  const at::Tensor& src_T_tgt, bool border, at::TensorList warped, const at::Tensor& coords,
                  const at::Tensor& z, const at::Tensor& valid, const at::Tensor& geometric_error) {
  AT_DISPATCH_FLOATING_TYPES(depth.scalar_type(), "asanet::inverse_warp", [&] {
    WarpForward<scalar_t>(src, depth, camera, src_T_tgt, border, warped, coords, z, valid, geometric_error).run();
  });
}

void warp_backward(at::TensorList grad_warped, const at::Tensor& grad_coords, const at::Tensor& grad_z,
                   const at::Tensor& grad_geometric_error, const at::Tensor& sampled_depth, at::TensorList src,
                   const at::Tensor& depth, const at::Tensor& camera, const at::Tensor& src_T_tgt, bool border,
                   at::TensorList grad_src, const at::Tensor& grad_depth, const at::Tensor& grad_src_T_tgt) {
  AT_DISPATCH_FLOATING_TYPES(depth.scalar_type(), "asanet::inverse_warp_backward", [&] {
    WarpBackward<scalar_t>(grad_warped, grad_coords, grad_z, grad_geometric_error, sampled_depth, src, depth, camera,
                           src_T_tgt, border, grad_src, grad_depth, grad_src_T_tgt)
        .run();
  });
}

}  // namespace

WarpKernels warp_kernels() { return {&warp_forward, &warp_backward}; }

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu
