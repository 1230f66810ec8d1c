// The geometry of inverse_warp (docs/operators.md#inverse_warp, paper eq. 1-2), row by row: the
// projection of a row of target pixels into the source camera, and the chain rule of the
// backward from the sampling coordinates and z back to depth and pose.
//
// Per target pixel p = (u, v, 1):  X = depth(p) K^-1 p,  X' = R(p) X + t(p),
// z = max(X'_z, 1e-3),  (u', v') = (K X')_xy / z.
//
// In this file: the camera and image shape (Camera, Shape), the row buffers of one image row
// (ProjectionRows), the projection (RowRays, project_row) and the chain rule of a row
// (chain_rule_row: whole vectors with a global pose, the other pixels one by one). Built per CPU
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
// Written twice with the same formulas, for whole vectors of a row with a global pose
// (chain_rule_vectors) and for one pixel (chain_rule_pixel). One template over scalar_t or
// at::vec::Vectorized of it (the way of common/ssim_window.h) gave the AVX2 build other roundings
// of some depth and pose gradients (the compiler contracts products into multiply-adds by how the
// expressions reach it), so the two stay as they are, and so do their results, bit for bit.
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

//! The chain rule of whole vectors of a row with a global pose: the depth's gradient written,
//! the pose's summed into row.row_sum (12 vector accumulators, then their lanes in order, in
//! double). Returns how many pixels it handled.
template <typename scalar_t>
int64_t chain_rule_vectors(const ChainRuleRow<scalar_t>& row) {
  using Vec = at::vec::Vectorized<scalar_t>;
  constexpr int64_t kLanes = Vec::size();
  const Camera<scalar_t>& camera = row.camera;
  const RowRays<scalar_t>& rays = row.rays;
  const scalar_t* pose = row.pose;
  const scalar_t* depth = row.depth;
  const scalar_t* grad_u = row.rows.grad_u;
  const scalar_t* grad_v = row.rows.grad_v;
  const scalar_t* u_src = row.rows.u_src;
  const scalar_t* v_src = row.rows.v_src;
  const scalar_t* z_clamped = row.rows.z_clamped;
  const scalar_t* z_unclamped = row.rows.z_unclamped;
  const scalar_t* grad_z = row.grad_z;
  const int64_t width = row.width;
  scalar_t* grad_depth = row.grad_depth;
  double* row_sum = row.row_sum;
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
      store_output(grad_depth + u, value, row.stream_output);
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

//! The chain rule of the pixel at column u: the depth's gradient written, the pose's written
//! (per-pixel pose) or added to row.row_sum in double (global pose).
template <typename scalar_t>
inline void chain_rule_pixel(const ChainRuleRow<scalar_t>& row, int64_t u) {
  const scalar_t* grad_u = row.rows.grad_u;
  const scalar_t* grad_v = row.rows.grad_v;
  const scalar_t* u_src = row.rows.u_src;
  const scalar_t* v_src = row.rows.v_src;
  const scalar_t* z_clamped = row.rows.z_clamped;
  const scalar_t* z_unclamped = row.rows.z_unclamped;
  const scalar_t* gz_row = row.grad_z;
  const scalar_t* k = row.camera.k;
  const RowRays<scalar_t>& rays = row.rays;
  const scalar_t min_depth = static_cast<scalar_t>(kMinSourceZ);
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
  const scalar_t pu = static_cast<scalar_t>(u), d = row.depth[u];
  const scalar_t ray0 = rays.step[0] * pu + rays.base[0];
  const scalar_t ray1 = rays.step[1] * pu + rays.base[1];
  const scalar_t ray2 = rays.step[2] * pu + rays.base[2];
  const scalar_t* T = row.per_pixel_pose ? row.pose + 12 * u : row.pose;
  if (row.grad_depth) {
    // d/d(depth) = (R^T g) . K^-1 p
    row.grad_depth[u] = (T[0] * g0 + T[4] * g1 + T[8] * g2) * ray0 + (T[1] * g0 + T[5] * g1 + T[9] * g2) * ray1 +
                        (T[2] * g0 + T[6] * g1 + T[10] * g2) * ray2;
  }
  if (!row.grad_pose && !row.row_sum) return;
  const scalar_t point[3] = {d * ray0, d * ray1, d * ray2};
  const scalar_t grad_point_src[3] = {g0, g1, g2};
  if (row.grad_pose) {
    scalar_t* out = row.grad_pose + 12 * u;
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) out[4 * i + j] = grad_point_src[i] * point[j];
      out[4 * i + 3] = grad_point_src[i];
    }
  } else {
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) row.row_sum[4 * i + j] += static_cast<double>(grad_point_src[i] * point[j]);
      row.row_sum[4 * i + 3] += static_cast<double>(grad_point_src[i]);
    }
  }
}

//! The chain rule of one row: whole vectors where the pose is global (chain_rule_vectors), the
//! other pixels one by one (chain_rule_pixel).
template <typename scalar_t>
void chain_rule_row(const ChainRuleRow<scalar_t>& row) {
  int64_t u = row.per_pixel_pose ? 0 : chain_rule_vectors(row);
  for (; u < row.width; ++u) chain_rule_pixel(row, u);
}

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu
