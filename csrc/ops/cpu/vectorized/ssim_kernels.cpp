// SSIM map (docs/operators.md#ssim) and photometric error (docs/operators.md#photometric_error,
// paper eq. 3) on the CPU: forward and hand-written backward, vectorised along rows with
// at::vec::Vectorized.
//
// Built once per CPU capability (see ssim_kernels.h); everything here lives in the namespace
// named by CPU_CAPABILITY so that the generic, AVX2 and AVX-512 copies do not clash.
//
// Parallel work is split into "units", one output row of one image plane, handed out in chunks of
// rows to whichever thread asks next (common/chunk_queue.h). Every output value is a fixed
// function of the input (the rows a chunk needs beyond its range are recomputed, never shared),
// so results are bitwise identical for any thread count and scheduling, and on every run.
#include "ssim_kernels.h"

#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>
#include <ATen/cpu/vec/vec.h>

#include <algorithm>
#include <cstdint>
#include <vector>

#include "common/aligned_buffer.h"
#include "common/chunk_queue.h"
#include "common/ssim_window.h"
#include "common/streaming_store.h"

namespace asanet::cpu {
namespace CPU_CAPABILITY {
namespace {

//! Data of an output gradient, or nullptr for an undefined tensor (a gradient not asked for).
template <typename S>
S* optional_output(const at::Tensor& tensor) {
  return tensor.defined() ? tensor.mutable_data_ptr<S>() : nullptr;
}

//! Rows per chunk of parallel work over `rows` rows of `width` (common/chunk_queue.h): about
//! 32768 values, fewer where the image is small (balanced_chunk), and at least 16 rows: the
//! backward recomputes two halo rows per chunk.
int64_t rows_per_chunk(int64_t rows, int64_t width) {
  return balanced_chunk(rows, std::max<int64_t>(16, 32768 / width), 16);
}

//! Takes chunks of the unit range (unit = plane * height + row) from `chunks` until none is
//! left, splits each into runs of rows of one plane and calls run(plane, row_begin, row_end) for
//! each.
template <typename Run>
void for_each_plane_run(ChunkQueue& chunks, int64_t height, Run&& run) {
  for (int64_t begin, end; chunks.next(begin, end);) {
    for (int64_t unit = begin; unit < end;) {
      const int64_t plane = unit / height;
      const int64_t row_begin = unit % height;
      const int64_t row_end = std::min(height, row_begin + (end - unit));
      run(plane, row_begin, row_end);
      unit += row_end - row_begin;
    }
  }
}

//! Per-thread rows of scratch: the five column sums of one output row.
template <typename S>
struct ColumnSumRows {
  explicit ColumnSumRows(int64_t width) : storage(5 * aligned_row_pitch<S>(width)) {
    const int64_t pitch = aligned_row_pitch<S>(width);
    S* base = storage.data();
    sums = {base, base + pitch, base + 2 * pitch, base + 3 * pitch, base + 4 * pitch};
  }
  AlignedBuffer<S> storage;
  ColumnSums<S> sums;
};

// ---------------------------------------------------------------------------------------------
// Backward core, shared by ssim_backward and photometric_error_backward.
// ---------------------------------------------------------------------------------------------

//! Gradient of one (H, W) plane pair for output rows [row_begin, row_end).
//!
//! weight_of(row, j, lane-typed ssim) returns the incoming gradient of SSIM at that window
//! divided by 9; finish(row, j, x, y, grad_x, grad_y) may add other terms before the store.
//! A ring of three rows holds the horizontally adjoined coefficients of window rows
//! row-1, row, row+1; each window row is computed once per call.
template <typename S>
class SsimPlaneBackward {
 public:
  //! `stream_output`: the gradients are stored with streaming stores (common/streaming_store.h).
  SsimPlaneBackward(int64_t width, bool stream_output)
      : width_(width), pitch_(aligned_row_pitch<S>(width)), stream_(stream_output), column_sums_(width),
        storage_((4 + 12) * pitch_) {}

  template <typename WeightOf, typename Finish>
  void run(const S* x, const S* y, int64_t height, int64_t row_begin, int64_t row_end,
           WeightOf&& weight_of, Finish&& finish, S* grad_x, S* grad_y) {
    // d_mean_x only reaches grad_x and d_mean_y only grad_y: a gradient not asked for skips its
    // coefficient row, its adjoint and its share of the gather.
    needed_[0] = grad_x != nullptr;
    needed_[1] = grad_y != nullptr;
    // Strip by strip (strip_count): the gradient at the strip's columns needs the adjoined
    // coefficients there, hence the coefficients one column wider and the column sums two.
    // Rows in registers need no scratch beyond the ring, which fits in L1: one strip.
    const int64_t strips = rows_in_registers<S>(width_) ? 1 : strip_count(width_);
    for (int64_t index = 0; index < strips; ++index) {
      const ColumnRange columns = strip(index, strips, width_);
      int64_t next_window_row = std::max<int64_t>(row_begin - 1, 0);
      for (int64_t row = row_begin; row < row_end; ++row) {
        for (; next_window_row <= std::min(row + 1, height - 1); ++next_window_row) {
          adjoint_window_row(x, y, height, next_window_row, columns, weight_of);
        }
        gather_row(x, y, height, row, columns, finish, grad_x, grad_y);
      }
    }
  }

 private:
  S* coefficients(int m) { return storage_.data() + m * pitch_; }
  S* ring(int64_t row, int m) { return storage_.data() + (4 + (row % 3) * 4 + m) * pitch_; }

  //! SSIM partials of window row `row`, then the horizontal adjoint into the ring.
  template <typename WeightOf>
  void adjoint_window_row(const S* x, const S* y, int64_t height, int64_t row, ColumnRange columns,
                          WeightOf& weight_of) {
#if defined(CPU_CAPABILITY_AVX512)
    if constexpr (std::is_same_v<S, float>) {
      if (rows_in_registers<S>(width_)) {
        float* const rows[4] = {ring(row, 0), ring(row, 1), ring(row, 2), ring(row, 3)};
        adjoint_window_row_in_registers(x, y, height, width_, row, needed_, weight_of, rows);
        return;
      }
    }
#endif
    const ColumnSums<S>& sums = column_sums_.sums;
    column_sums(x, y, height, width_, row, sums, widened(columns, 2, width_));
    S* d_mean_x = coefficients(0);
    S* d_mean_y = coefficients(1);
    S* d_square = coefficients(2);
    S* d_cross = coefficients(3);
    const ColumnRange windows = widened(columns, 1, width_);
    for_each_window(sums, width_, windows, [&](int64_t j, auto sum_x, auto sum_y, auto sum_xx, auto sum_yy,
                                               auto sum_xy) {
      using T = decltype(sum_x);
      const SsimTerms<T> terms = ssim_terms(sum_x, sum_y, sum_xx, sum_yy, sum_xy);
      const T weight = weight_of(row, j, ssim_value(terms));
      const SsimCoefficients<T> c = ssim_coefficients(terms, weight);
      if (needed_[0]) store(d_mean_x + j, c.d_mean_x);
      if (needed_[1]) store(d_mean_y + j, c.d_mean_y);
      store(d_square + j, c.d_square);
      store(d_cross + j, c.d_cross);
    });
    for (int m = 0; m < 4; ++m) {
      if (needed_[m]) adjoint_row(coefficients(m), width_, ring(row, m), columns);
    }
  }

  //! Vertical adjoint of the ring at output row `row`, combined with x and y at that row.
  template <typename Finish>
  void gather_row(const S* x, const S* y, int64_t height, int64_t row, ColumnRange columns, Finish& finish,
                  S* grad_x, S* grad_y) {
    AdjointRows<S> rows[4];
    for (int m = 0; m < 4; ++m) {
      rows[m] = AdjointRows<S>::at(row, height, ring(row + 2, m), ring(row, m), ring(row + 1, m));
    }
    const int64_t offset = row * width_;
    for_each_column<S>(columns.begin, columns.end, [&](int64_t j, auto lane) {
      using T = typename decltype(lane)::type;
      const T x_value = load<T>(x + offset + j), y_value = load<T>(y + offset + j);
      const T zero(S(0));
      const T d_mean_x = needed_[0] ? rows[0].template sum<T>(j) : zero;
      const T d_mean_y = needed_[1] ? rows[1].template sum<T>(j) : zero;
      const T d_square = rows[2].template sum<T>(j), d_cross = rows[3].template sum<T>(j);
      T gx = d_mean_x + (x_value + x_value) * d_square + y_value * d_cross;
      T gy = d_mean_y + (y_value + y_value) * d_square + x_value * d_cross;
      finish(row, j, x_value, y_value, gx, gy);
      if (grad_x != nullptr) store_output(grad_x + offset + j, gx, stream_);
      if (grad_y != nullptr) store_output(grad_y + offset + j, gy, stream_);
    });
  }

  int64_t width_;
  int64_t pitch_;  // values from one scratch row to the next (aligned_row_pitch)
  bool stream_;
  ColumnSumRows<S> column_sums_;
  AlignedBuffer<S> storage_;  // 4 coefficient rows, then the ring: 3 rows x 4 coefficients
  bool needed_[4] = {true, true, true, true};  // which coefficient rows the asked-for gradients use
};

// ---------------------------------------------------------------------------------------------
// ssim
// ---------------------------------------------------------------------------------------------

template <typename S>
void ssim_forward_impl(const S* x, const S* y, S* out, int64_t planes, int64_t height, int64_t width) {
  const int64_t plane_size = height * width;
  parallel_for_chunks(planes * height, rows_per_chunk(planes * height, width), [&](ChunkQueue& chunks) {
    ColumnSumRows<S> scratch(width);
    for_each_plane_run(chunks, height, [&](int64_t plane, int64_t row_begin, int64_t row_end) {
      const S* x_plane = x + plane * plane_size;
      const S* y_plane = y + plane * plane_size;
      for (int64_t row = row_begin; row < row_end; ++row) {
        S* out_row = out + plane * plane_size + row * width;
        auto store_ssim = [&](int64_t j, auto sx, auto sy, auto sxx, auto syy, auto sxy) {
          store(out_row + j, ssim_value(ssim_terms(sx, sy, sxx, syy, sxy)));
        };
        for_each_window_of_row(x_plane, y_plane, height, width, row, scratch.sums, store_ssim);
      }
    });
  });
}

template <typename S>
void ssim_backward_impl(const S* grad, const S* x, const S* y, S* grad_x, S* grad_y, int64_t planes,
                        int64_t height, int64_t width) {
  const int64_t plane_size = height * width;
  const int64_t output_bytes = ((grad_x != nullptr) + (grad_y != nullptr)) * planes * plane_size * int64_t(sizeof(S));
  const bool stream_output = streams_output<S>(output_bytes);
  parallel_for_chunks(planes * height, rows_per_chunk(planes * height, width), [&](ChunkQueue& chunks) {
    SsimPlaneBackward<S> backward(width, stream_output);
    for_each_plane_run(chunks, height, [&](int64_t plane, int64_t row_begin, int64_t row_end) {
      const int64_t offset = plane * plane_size;
      const S* grad_plane = grad + offset;
      auto weight_of = [&](int64_t row, int64_t j, auto ssim) {
        using T = decltype(ssim);
        return T(load<T>(grad_plane + row * width + j) * T(S(1) / S(9)));
      };
      auto finish = [](int64_t, int64_t, const auto&, const auto&, auto&, auto&) {};
      backward.run(x + offset, y + offset, height, row_begin, row_end, weight_of, finish,
                   grad_x ? grad_x + offset : nullptr, grad_y ? grad_y + offset : nullptr);
    });
    stream_fence();
  });
}

// ---------------------------------------------------------------------------------------------
// photometric_error (paper eq. 3):
//   pe = alpha mean_c clamp((1 - SSIM_c) / 2, 0, 1) + (1 - alpha) mean_c |pred_c - target_c|.
// One pass: per output row, the channels are visited in order and both channel sums accumulate
// in per-thread rows of W values; no SSIM map is written. The backward is fused the same way:
// the SSIM gradient of each window is formed from the recomputed window on the fly, and the L1
// term is added while each gradient pixel is stored.
// ---------------------------------------------------------------------------------------------

//! Offsets of the (image, channel) planes of an input whose rows are contiguous: batch and
//! channel strides are free, so channel slices such as warped[:, :3] are read in place.
struct PlaneStrides {
  int64_t batch, channel;
  int64_t of(int64_t image, int64_t channel_index) const { return image * batch + channel_index * channel; }
};

inline PlaneStrides plane_strides(const at::Tensor& tensor) { return {tensor.stride(0), tensor.stride(1)}; }

template <typename S>
void photometric_error_forward_impl(const S* pred, PlaneStrides pred_strides, const S* target,
                                    PlaneStrides target_strides, S alpha, S* error, int64_t batch,
                                    int64_t channels, int64_t height, int64_t width) {
  const int64_t plane_size = height * width;
  parallel_for_chunks(batch * height, rows_per_chunk(batch * height, width), [&](ChunkQueue& chunks) {
    ColumnSumRows<S> scratch(width);
    // Two pairs of rows (SSIM and L1 sums), one written per channel while the other is read: the
    // window loop stores only values computed from its inputs (see for_each_column).
    const int64_t pitch = aligned_row_pitch<S>(width);
    AlignedBuffer<S> accumulators(4 * pitch);
    const ColumnRange columns{0, width};
    for_each_plane_run(chunks, height, [&](int64_t image, int64_t row_begin, int64_t row_end) {
      for (int64_t row = row_begin; row < row_end; ++row) {
        for (int64_t channel = 0; channel < channels; ++channel) {
          const S* pred_plane = pred + pred_strides.of(image, channel);
          const S* target_plane = target + target_strides.of(image, channel);
          const S* pred_row = pred_plane + row * width;
          const S* target_row = target_plane + row * width;
          const bool first = channel == 0;
          const S* ssim_before = accumulators.data() + 2 * ((channel + 1) % 2) * pitch;
          const S* l1_before = ssim_before + pitch;
          S* ssim_sum = accumulators.data() + 2 * (channel % 2) * pitch;
          S* l1_sum = ssim_sum + pitch;
          auto accumulate = [&](int64_t j, auto sx, auto sy, auto sxx, auto syy, auto sxy) {
            using T = decltype(sx);
            const T half(S(0.5)), one(S(1));
            const T ssim_error = clamp_unit_interval(T((one - ssim_value(ssim_terms(sx, sy, sxx, syy, sxy))) * half));
            const T difference = absolute(T(load<T>(pred_row + j) - load<T>(target_row + j)));
            store(ssim_sum + j, first ? ssim_error : T(load<T>(ssim_before + j) + ssim_error));
            store(l1_sum + j, first ? difference : T(load<T>(l1_before + j) + difference));
          };
          for_each_window_of_row(pred_plane, target_plane, height, width, row, scratch.sums, accumulate);
        }
        const S* ssim_sum = accumulators.data() + 2 * ((channels - 1) % 2) * pitch;
        const S* l1_sum = ssim_sum + pitch;
        S* error_row = error + image * plane_size + row * width;
        for_each_column<S>(columns.begin, columns.end, [&](int64_t j, auto lane) {
          using T = typename decltype(lane)::type;
          const T count(static_cast<S>(channels));
          const T ssim_mean = load<T>(ssim_sum + j) / count;
          const T l1_mean = load<T>(l1_sum + j) / count;
          store(error_row + j, T(T(alpha) * ssim_mean + T(S(1) - alpha) * l1_mean));
        });
      }
    });
  });
}

template <typename S>
void photometric_error_backward_impl(const S* grad, const S* pred, PlaneStrides pred_strides, const S* target,
                                     PlaneStrides target_strides, S alpha, S* grad_pred, S* grad_target,
                                     int64_t batch, int64_t channels, int64_t height, int64_t width) {
  const int64_t plane_size = height * width;
  // d pe / d SSIM_c = -alpha / (2 C) inside the clamp's range; the window mean adds 1/9.
  const S ssim_scale = -alpha / (S(2) * S(channels)) / S(9);
  const S l1_scale = (S(1) - alpha) / S(channels);
  const int64_t output_bytes =
      ((grad_pred != nullptr) + (grad_target != nullptr)) * batch * channels * plane_size * int64_t(sizeof(S));
  const bool stream_output = streams_output<S>(output_bytes);
  parallel_for_chunks(batch * height, rows_per_chunk(batch * height, width), [&](ChunkQueue& chunks) {
    SsimPlaneBackward<S> backward(width, stream_output);
    for_each_plane_run(chunks, height, [&](int64_t image, int64_t row_begin, int64_t row_end) {
      const S* grad_image = grad + image * plane_size;
      for (int64_t channel = 0; channel < channels; ++channel) {
        const int64_t offset = (image * channels + channel) * plane_size;
        auto weight_of = [&](int64_t row, int64_t j, auto ssim) {
          using T = decltype(ssim);
          const T one(S(1)), half(S(0.5));
          const T incoming = load<T>(grad_image + row * width + j) * T(ssim_scale);
          return where_in_unit_interval(T((one - ssim) * half), incoming);
        };
        auto finish = [&](int64_t row, int64_t j, const auto& p, const auto& t, auto& gp, auto& gt) {
          using T = std::decay_t<decltype(p)>;
          const T l1 = load<T>(grad_image + row * width + j) * T(l1_scale) * sign_of(T(p - t));
          gp = gp + l1;
          gt = gt - l1;
        };
        backward.run(pred + pred_strides.of(image, channel), target + target_strides.of(image, channel), height,
                     row_begin, row_end, weight_of, finish,
                     grad_pred ? grad_pred + offset : nullptr, grad_target ? grad_target + offset : nullptr);
      }
    });
    stream_fence();
  });
}

void ssim_forward(const at::Tensor& x, const at::Tensor& y, const at::Tensor& ssim) {
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "asanet::ssim", [&] {
    ssim_forward_impl(x.const_data_ptr<scalar_t>(), y.const_data_ptr<scalar_t>(),
                      ssim.mutable_data_ptr<scalar_t>(), x.size(0) * x.size(1), x.size(2), x.size(3));
  });
}

void ssim_backward(const at::Tensor& grad, const at::Tensor& x, const at::Tensor& y,
                   const at::Tensor& grad_x, const at::Tensor& grad_y) {
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "asanet::ssim_backward", [&] {
    ssim_backward_impl(grad.const_data_ptr<scalar_t>(), x.const_data_ptr<scalar_t>(),
                       y.const_data_ptr<scalar_t>(), optional_output<scalar_t>(grad_x),
                       optional_output<scalar_t>(grad_y), x.size(0) * x.size(1), x.size(2), x.size(3));
  });
}

void photometric_error_forward(const at::Tensor& pred, const at::Tensor& target, double alpha,
                               const at::Tensor& error) {
  AT_DISPATCH_FLOATING_TYPES(pred.scalar_type(), "asanet::photometric_error", [&] {
    photometric_error_forward_impl(pred.const_data_ptr<scalar_t>(), plane_strides(pred),
                                   target.const_data_ptr<scalar_t>(), plane_strides(target),
                                   static_cast<scalar_t>(alpha), error.mutable_data_ptr<scalar_t>(),
                                   pred.size(0), pred.size(1), pred.size(2), pred.size(3));
  });
}

void photometric_error_backward(const at::Tensor& grad, const at::Tensor& pred, const at::Tensor& target,
                                double alpha, const at::Tensor& grad_pred, const at::Tensor& grad_target) {
  AT_DISPATCH_FLOATING_TYPES(pred.scalar_type(), "asanet::photometric_error_backward", [&] {
    photometric_error_backward_impl(grad.const_data_ptr<scalar_t>(), pred.const_data_ptr<scalar_t>(),
                                    plane_strides(pred), target.const_data_ptr<scalar_t>(), plane_strides(target),
                                    static_cast<scalar_t>(alpha),
                                    optional_output<scalar_t>(grad_pred),
                                    optional_output<scalar_t>(grad_target), pred.size(0), pred.size(1),
                                    pred.size(2), pred.size(3));
  });
}

}  // namespace

SsimKernels ssim_kernels() {
  return {&ssim_forward, &ssim_backward, &photometric_error_forward, &photometric_error_backward};
}

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu
