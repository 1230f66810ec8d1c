// The geometric error of paper eq. 5 (docs/operators.md#geometric_error) and its backward over a
// run of pixels, shared by the geometric_error kernels and inverse_warp_geometric's warp
// (inverse_warp_kernels.cpp), so that both give bitwise the same values:
//   error = |z - D'| / (z + D'),
// with z the target depth seen from the source camera and D' the source depth sampled at the
// warped coordinates. Backward, with d = z - D', s = z + D' and g the incoming gradient:
//   d error / d z  = (g / s) (sgn d - |d| / s),   d error / d D' = (g / s) (-sgn d - |d| / s)
// (sgn 0 = 0, as torch's abs backward). Built per CPU capability, in the namespace CPU_CAPABILITY.
#pragma once

#ifndef CPU_CAPABILITY
#error "geometric_error_rows.h is built per CPU capability: include it only from csrc/ops/cpu/vectorized/"
#endif

#include <ATen/cpu/vec/vec.h>

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "common/streaming_store.h"

namespace asanet::cpu {
namespace CPU_CAPABILITY {

//! error[i] for i < count: a plain loop, which the compiler vectorises.
template <typename scalar_t>
inline void geometric_error_run(const scalar_t* __restrict zs, const scalar_t* __restrict depths, int64_t count,
                                scalar_t* __restrict error) {
  for (int64_t i = 0; i < count; ++i) error[i] = std::abs(zs[i] - depths[i]) / (zs[i] + depths[i]);
}

// In vectors with at::vec, the last one partial (the gradients streamed where `stream`:
// common/streaming_store.h), so that every pixel gets the same arithmetic wherever it falls in a
// run: the warp's rows and this op's runs split the pixels differently, and a scalar tail's
// std::fma rounds once where the generic build's fmsub rounds twice. |d| / s - sgn d and
// |d| / s + sgn d are explicit multiply-adds, so the compiler cannot fuse them one way in one
// copy of the loop and another way in the other (it did: streamed and plain gradients differed
// in the last bit):
//   d error / d z = -(g/s) (|d|/s - sgn d),   d error / d D' = -(g/s) (|d|/s + sgn d).
template <typename scalar_t, bool kGradZ, bool kGradDepth>
void geometric_error_backward_run(const scalar_t* __restrict grad, const scalar_t* __restrict zs,
                                  const scalar_t* __restrict depths, int64_t count, scalar_t* __restrict grad_z,
                                  scalar_t* __restrict grad_depth, bool stream) {
  using Vec = at::vec::Vectorized<scalar_t>;
  const Vec zero(scalar_t(0)), one(scalar_t(1));
  for (int64_t i = 0; i < count; i += Vec::size()) {
    const int64_t n = std::min<int64_t>(Vec::size(), count - i);
    const Vec z = Vec::loadu(zs + i, n), depth = Vec::loadu(depths + i, n);
    const Vec difference = z - depth;
    const Vec inverse_sum = one / (z + depth);
    const Vec sign = difference.gt(zero) - difference.lt(zero);
    const Vec scaled = Vec::loadu(grad + i, n) * inverse_sum;
    const Vec magnitude = difference.abs();
    if (kGradZ) {
      store_output(grad_z + i, Vec(scaled * at::vec::fmsub(magnitude, inverse_sum, sign)).neg(), n, stream);
    }
    if (kGradDepth) {
      store_output(grad_depth + i, Vec(scaled * at::vec::fmadd(magnitude, inverse_sum, sign)).neg(), n, stream);
    }
  }
}

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu
