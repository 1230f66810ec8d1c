// geometric_error on the CPU (docs/operators.md#geometric_error, paper eq. 5, SC-SfMLearner's depth
// consistency): error = |z - D'| / (z + D') and its backward, written once for this op and for
// inverse_warp_geometric (geometric_error_rows.h). One pass over the pixels in each direction
// instead of the four forward and ten backward elementwise passes of the stock-torch expression.
//
// Loops over contiguous runs of pixels, branch-free: the forward a plain loop the compiler
// vectorises (the AVX2 copy of this unit gets 256-bit lanes), the backward in at::vec with its
// gradients streamed when large. Every output element is written by one thread.
// Built once per CPU capability (see geometric_error_kernels.h).
#include "geometric_error_kernels.h"

#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>
#include <ATen/cpu/vec/vec.h>

#include <algorithm>
#include <cmath>

#include "common/chunk_queue.h"
#include "common/streaming_store.h"
#include "cpu/vectorized/geometric_error_rows.h"

namespace asanet::cpu {
namespace CPU_CAPABILITY {
namespace {

constexpr int64_t kGrain = 16384;  // pixels per chunk of parallel work (common/chunk_queue.h)
constexpr int64_t kSmallestGrain = 1024;  // ... and at least this many where images are small

// Calls body(b, first, count) for runs of pixels of one image plane, in parallel.
template <typename Body>
void for_each_run(int64_t batch, int64_t plane, const Body& body) {
  const int64_t pixels = batch * plane;
  parallel_for_chunks(pixels, balanced_chunk(pixels, kGrain, kSmallestGrain), [&](ChunkQueue& chunks) {
    for (int64_t begin, end; chunks.next(begin, end);) {
      for (int64_t index = begin; index < end;) {
        const int64_t b = index / plane, first = index % plane;
        const int64_t count = std::min(end - index, plane - first);
        body(b, first, count);
        index += count;
      }
    }
    stream_fence();
  });
}

template <typename scalar_t>
void forward_kernel(const at::Tensor& z, const at::Tensor& interpolated_depth, const at::Tensor& error) {
  const int64_t batch = z.size(0), plane = z.size(2) * z.size(3);
  const int64_t z_stride = z.stride(0), depth_stride = interpolated_depth.stride(0);
  const scalar_t* z_ptr = z.const_data_ptr<scalar_t>();
  const scalar_t* depth_ptr = interpolated_depth.const_data_ptr<scalar_t>();
  scalar_t* error_ptr = error.mutable_data_ptr<scalar_t>();
  for_each_run(batch, plane, [&](int64_t b, int64_t first, int64_t count) {
    geometric_error_run(z_ptr + b * z_stride + first, depth_ptr + b * depth_stride + first, count,
                        error_ptr + b * plane + first);
  });
}

template <typename scalar_t>
void backward_kernel(const at::Tensor& grad, const at::Tensor& z, const at::Tensor& interpolated_depth,
                     const at::Tensor& grad_z, const at::Tensor& grad_interpolated_depth) {
  const int64_t batch = z.size(0), plane = z.size(2) * z.size(3);
  const int64_t z_stride = z.stride(0), depth_stride = interpolated_depth.stride(0);
  const scalar_t* grad_ptr = grad.const_data_ptr<scalar_t>();
  const scalar_t* z_ptr = z.const_data_ptr<scalar_t>();
  const scalar_t* depth_ptr = interpolated_depth.const_data_ptr<scalar_t>();
  scalar_t* grad_z_ptr = grad_z.defined() ? grad_z.mutable_data_ptr<scalar_t>() : nullptr;
  scalar_t* grad_depth_ptr = grad_interpolated_depth.defined() ? grad_interpolated_depth.mutable_data_ptr<scalar_t>() : nullptr;
  // The gradients go to inverse_warp's backward, after the photometric one: streamed from
  // kStreamingBytes on.
  const int64_t output_bytes = (grad_z.defined() ? grad_z.nbytes() : 0) +
                               (grad_interpolated_depth.defined() ? grad_interpolated_depth.nbytes() : 0);
  const bool stream = streams_output<scalar_t>(static_cast<int64_t>(output_bytes));
  for_each_run(batch, plane, [&](int64_t b, int64_t first, int64_t count) {
    const int64_t out = b * plane + first;
    const scalar_t* g = grad_ptr + out;
    const scalar_t* zs = z_ptr + b * z_stride + first;
    const scalar_t* depths = depth_ptr + b * depth_stride + first;
    scalar_t* gz = grad_z_ptr ? grad_z_ptr + out : nullptr;
    scalar_t* gd = grad_depth_ptr ? grad_depth_ptr + out : nullptr;
    if (gz && gd) {
      geometric_error_backward_run<scalar_t, true, true>(g, zs, depths, count, gz, gd, stream);
    } else if (gz) {
      geometric_error_backward_run<scalar_t, true, false>(g, zs, depths, count, gz, gd, stream);
    } else if (gd) {
      geometric_error_backward_run<scalar_t, false, true>(g, zs, depths, count, gz, gd, stream);
    }
  });
}

void geometric_error_forward(const at::Tensor& z, const at::Tensor& interpolated_depth, const at::Tensor& error) {
  AT_DISPATCH_FLOATING_TYPES(z.scalar_type(), "asanet::geometric_error", [&] {
    forward_kernel<scalar_t>(z, interpolated_depth, error);
  });
}

void geometric_error_backward(const at::Tensor& grad, const at::Tensor& z, const at::Tensor& interpolated_depth,
                              const at::Tensor& grad_z, const at::Tensor& grad_interpolated_depth) {
  AT_DISPATCH_FLOATING_TYPES(z.scalar_type(), "asanet::geometric_error_backward", [&] {
    backward_kernel<scalar_t>(grad, z, interpolated_depth, grad_z, grad_interpolated_depth);
  });
}

}  // namespace

GeometricErrorKernels geometric_error_kernels() { return {&geometric_error_forward, &geometric_error_backward}; }

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu
