// The geometry of inverse_warp (docs/operators.md#inverse_warp, paper eq. 1-2), row by row: the
// projection of a row of target pixels into the source camera, and the chain rule of the
// backward from the sampling coordinates and z back to depth and pose.
//
// Per target pixel p = (u, v, 1):  X = depth(p) K^-1 p,  X' = R(p) X + t(p),
// z = max(X'_z, 1e-3),  (u', v') = (K X')_xy / z.
//
// In this file: the camera and image shape (Camera, Shape), the row buffers of one image row
// (ProjectionRows), the projection (RowRays, project_row) and the chain rule of a row
// (chain_rule_row: written once for a pixel or a vector of pixels, run on whole vectors with a
// global pose and on the other pixels one by one). Built per CPU
// capability with the kernels (inverse_warp_kernels.cpp), in the namespace CPU_CAPABILITY.
#pragma once

#ifndef CPU_CAPABILITY
#error "inverse_warp_geometry.h is built per CPU capability: include it only from csrc/ops/cpu/vectorized/"
#endif

#include <ATen/core/Tensor.h>
#include <ATen/cpu/vec/vec.h>

#include <cstdint>
#include <type_traits>
#include <vector>

#include "common/aligned_buffer.h"
#include "common/streaming_store.h"

namespace asanet::cpu {
namespace CPU_CAPABILITY {

//! The clamp of the source-camera z (MIN_SOURCE_Z of python/asanet/ops/reference.py); not MIN_DEPTH, DepthNet's range.
constexpr double kMinSourceZ = 1e-3;

template <typename scalar_t>
struct Camera {
  scalar_t k[9];
  scalar_t k_inv[9];
};

//! The cameras of a (B, 18) float64 table (per batch element K, row-major 3x3, then K^-1).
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

//! The shape of the source image (its parts' channels together) and whether the pose is per pixel.
struct Shape {
  int64_t batch, channels, height, width;
  bool per_pixel_pose;
  int64_t plane() const { return height * width; }
};

//! The buffers of one image row, each starting on a cache line: the projection's (u', v'),
//! clamped and unclamped z and, for the backward, d(loss)/d(u', v') (nullptr in the forward's).
template <typename scalar_t>
struct ProjectionRows {
  ProjectionRows(int64_t width, bool with_gradients)
      : pitch(aligned_row_pitch<scalar_t>(width)), storage((with_gradients ? 6 : 4) * pitch) {
    u_src = storage.data();
    v_src = u_src + pitch;
    z_clamped = v_src + pitch;
    z_unclamped = z_clamped + pitch;
    grad_u = with_gradients ? z_unclamped + pitch : nullptr;
    grad_v = with_gradients ? grad_u + pitch : nullptr;
  }

  int64_t pitch;
  AlignedBuffer<scalar_t> storage;
  scalar_t *u_src, *v_src, *z_clamped, *z_unclamped, *grad_u, *grad_v;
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

//! project_row of row v of one image (depth: the row's depth), into `rows`.
template <typename scalar_t>
void project_row(const Shape& s, const Camera<scalar_t>& camera, const RowRays<scalar_t>& rays, const scalar_t* pose,
                 const scalar_t* depth, ProjectionRows<scalar_t>& rows) {
  if (s.per_pixel_pose) {
    project_row<scalar_t, true>(camera, rays, pose, depth, s.width, rows.u_src, rows.v_src, rows.z_clamped,
                                rows.z_unclamped);
  } else {
    project_row<scalar_t, false>(camera, rays, pose, depth, s.width, rows.u_src, rows.v_src, rows.z_clamped,
                                 rows.z_unclamped);
  }
}

// ---------------------------------------------------------------------------------------------
// The chain rule from (u', v') and z back to depth and pose:
// (u', v') = P_xy / z with P = K X', z = max(X'_z, 1e-3), X' = R X + t, X = depth K^-1 p.
// Written once (point_gradient, depth_gradient) over T = scalar_t for one pixel or
// at::vec::Vectorized<scalar_t> for a vector of pixels of a row, the way of common/ssim_window.h,
// and inlined into both loops. The loops differ only in what they do with the result: whole
// vectors of a row with a global pose sum the pose's gradient in vector accumulators
// (chain_rule_vectors), the other pixels one by one in double or into a per-pixel pose's
// gradient (chain_rule_pixel). Where the build has FMA the compiler contracts products into
// multiply-adds by the shape of the code around them, so the one-pixel form keeps the clamp's
// term of z in a branch (where_z_passes_clamp): evaluated unconditionally, it was contracted
// otherwise and some depth and pose gradients were rounded differently.
// ---------------------------------------------------------------------------------------------

//! One row of the chain rule: what it reads (the projection's rows, with d(loss)/d(u', v') in
//! grad_u, grad_v; the row's depth and pose; d(loss)/dz, nullptr for zeros) and what it writes,
//! each nullptr when not asked for: d(loss)/d(depth) (streamed where `stream_output`), the
//! per-pixel pose's gradient (12 values a pixel), or a global pose's gradient summed into
//! `row_sum` (12 doubles).
template <typename scalar_t>
struct ChainRuleRow {
  const Camera<scalar_t>& camera;
  const RowRays<scalar_t>& rays;
  const ProjectionRows<scalar_t>& rows;
  const scalar_t* depth;
  const scalar_t* pose;  // the row's first per-pixel pose, or the global pose
  const scalar_t* grad_z;
  int64_t width;
  bool per_pixel_pose;
  scalar_t* grad_depth;
  scalar_t* grad_pose;
  double* row_sum;
  bool stream_output;
};

//! The lanes of T (scalar_t: one pixel; Vectorized<scalar_t>: a vector of pixels) at pointer.
template <typename T, typename scalar_t>
__attribute__((always_inline)) inline T load_lanes(const scalar_t* pointer) {
  if constexpr (std::is_same_v<T, scalar_t>) {
    return *pointer;
  } else {
    return T::loadu(pointer);
  }
}

//! value() where the unclamped z passes the clamp of z (torch.clamp passes the gradient where
//! the input is >= the bound), else 0; a NaN z fails it, and makes everything NaN through 1/z
//! already. One pixel evaluates value() only where z passes, as a branch.
template <typename scalar_t, typename Value>
__attribute__((always_inline)) inline scalar_t where_z_passes_clamp(scalar_t z_unclamped, Value&& value) {
  return z_unclamped >= static_cast<scalar_t>(kMinSourceZ) ? value() : scalar_t(0);
}
template <typename scalar_t, typename Value>
__attribute__((always_inline)) inline at::vec::Vectorized<scalar_t> where_z_passes_clamp(
    const at::vec::Vectorized<scalar_t>& z_unclamped, Value&& value) {
  using Vec = at::vec::Vectorized<scalar_t>;
  return Vec::blendv(Vec(scalar_t(0)), value(), z_unclamped >= Vec(static_cast<scalar_t>(kMinSourceZ)));
}

//! The column coordinate u of the pixel at u, or of each lane of the vector of pixels from u.
template <typename T, typename scalar_t>
__attribute__((always_inline)) inline T pixel_columns(int64_t u) {
  if constexpr (std::is_same_v<T, scalar_t>) {
    return static_cast<scalar_t>(u);
  } else {
    return T(static_cast<scalar_t>(u)) + T::arange(scalar_t(0), scalar_t(1));
  }
}

//! The row's camera and rays as T: K's first two rows, and K^-1 p = step * u + base.
template <typename T>
struct ChainRuleCamera {
  T k[6], step[3], base[3];
  template <typename scalar_t>
  ChainRuleCamera(const Camera<scalar_t>& camera, const RowRays<scalar_t>& rays) {
    for (int i = 0; i < 6; ++i) k[i] = T(camera.k[i]);
    for (int i = 0; i < 3; ++i) {
      step[i] = T(rays.step[i]);
      base[i] = T(rays.base[i]);
    }
  }
};

//! d(loss)/dX' (`g`, the source-camera point) and the ray K^-1 p at pixel u, or at the vector of
//! pixels from u.
template <typename T>
struct PointGradient {
  T g[3], ray[3];
};

template <typename T, typename scalar_t>
__attribute__((always_inline)) inline PointGradient<T> point_gradient(const ChainRuleRow<scalar_t>& row,
                                                                      const ChainRuleCamera<T>& camera, int64_t u) {
  const ProjectionRows<scalar_t>& rows = row.rows;
  const T gu = load_lanes<T>(rows.grad_u + u), gv = load_lanes<T>(rows.grad_v + u);
  const T inv_z = T(scalar_t(1)) / load_lanes<T>(rows.z_clamped + u);
  const T grad_px = gu * inv_z, grad_py = gv * inv_z;
  const T grad_zc = where_z_passes_clamp(load_lanes<T>(rows.z_unclamped + u), [&]() __attribute__((always_inline)) {
    const T incoming_z = row.grad_z ? load_lanes<T>(row.grad_z + u) : T(scalar_t(0));
    return T(incoming_z - (gu * load_lanes<T>(rows.u_src + u) + gv * load_lanes<T>(rows.v_src + u)) * inv_z);
  });
  const T* k = camera.k;
  const T pu = pixel_columns<T, scalar_t>(u);
  return {{k[0] * grad_px + k[3] * grad_py, k[1] * grad_px + k[4] * grad_py,
           k[2] * grad_px + k[5] * grad_py + grad_zc},
          {camera.step[0] * pu + camera.base[0], camera.step[1] * pu + camera.base[1],
           camera.step[2] * pu + camera.base[2]}};
}

//! d(loss)/d(depth) = (R^T g) . K^-1 p, with R the first three columns of `pose` (3 x 4, row-major).
template <typename T>
__attribute__((always_inline)) inline T depth_gradient(const PointGradient<T>& p, const T* pose) {
  const T* g = p.g;
  return (pose[0] * g[0] + pose[4] * g[1] + pose[8] * g[2]) * p.ray[0] +
         (pose[1] * g[0] + pose[5] * g[1] + pose[9] * g[2]) * p.ray[1] +
         (pose[2] * g[0] + pose[6] * g[1] + pose[10] * g[2]) * p.ray[2];
}

//! The chain rule of whole vectors of a row with a global pose: the depth's gradient written,
//! the pose's (d/dT[i][j] = g_i X_j, d/dt_i = g_i) summed into row.row_sum (12 vector
//! accumulators, then their lanes in order, in double). Returns how many pixels it handled.
template <typename scalar_t>
int64_t chain_rule_vectors(const ChainRuleRow<scalar_t>& row) {
  using Vec = at::vec::Vectorized<scalar_t>;
  constexpr int64_t kLanes = Vec::size();
  const ChainRuleCamera<Vec> camera(row.camera, row.rays);
  Vec pose[12], sums[12];
  for (int i = 0; i < 12; ++i) {
    pose[i] = Vec(row.pose[i]);
    sums[i] = Vec(scalar_t(0));
  }
  int64_t u = 0;
  for (; u + kLanes <= row.width; u += kLanes) {
    const PointGradient<Vec> p = point_gradient(row, camera, u);
    if (row.grad_depth) store_output(row.grad_depth + u, depth_gradient(p, pose), row.stream_output);
    if (row.row_sum) {
      const Vec d = Vec::loadu(row.depth + u);
      const Vec point[3] = {d * p.ray[0], d * p.ray[1], d * p.ray[2]};
      for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) sums[4 * i + j] = sums[4 * i + j] + p.g[i] * point[j];
        sums[4 * i + 3] = sums[4 * i + 3] + p.g[i];
      }
    }
  }
  if (row.row_sum) {
    for (int i = 0; i < 12; ++i) {
      scalar_t lanes[kLanes];
      sums[i].store(lanes);
      for (int64_t lane = 0; lane < kLanes; ++lane) row.row_sum[i] += static_cast<double>(lanes[lane]);
    }
  }
  return u;
}

//! The chain rule of the pixel at column u: the depth's gradient written, the pose's written
//! (per-pixel pose) or added to row.row_sum in double (global pose).
template <typename scalar_t>
inline void chain_rule_pixel(const ChainRuleRow<scalar_t>& row, const ChainRuleCamera<scalar_t>& camera,
                             int64_t u) {
  const PointGradient<scalar_t> p = point_gradient(row, camera, u);
  const scalar_t* pose = row.per_pixel_pose ? row.pose + 12 * u : row.pose;
  if (row.grad_depth) row.grad_depth[u] = depth_gradient(p, pose);
  if (!row.grad_pose && !row.row_sum) return;
  const scalar_t d = row.depth[u];
  const scalar_t point[3] = {d * p.ray[0], d * p.ray[1], d * p.ray[2]};
  if (row.grad_pose) {
    scalar_t* out = row.grad_pose + 12 * u;
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) out[4 * i + j] = p.g[i] * point[j];
      out[4 * i + 3] = p.g[i];
    }
  } else {
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) row.row_sum[4 * i + j] += static_cast<double>(p.g[i] * point[j]);
      row.row_sum[4 * i + 3] += static_cast<double>(p.g[i]);
    }
  }
}

//! The chain rule of one row: whole vectors where the pose is global (chain_rule_vectors), the
//! other pixels one by one (chain_rule_pixel).
template <typename scalar_t>
void chain_rule_row(const ChainRuleRow<scalar_t>& row) {
  int64_t u = row.per_pixel_pose ? 0 : chain_rule_vectors(row);
  const ChainRuleCamera<scalar_t> camera(row.camera, row.rays);
  for (; u < row.width; ++u) chain_rule_pixel(row, camera, u);
}

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu
