// The per-pixel poses of the motion field on the CPU (docs/operators.md#motion_field_pose, paper
// §3.3): for every pixel p with residual ΔT(p) = (r, t_Δ) (axis-angle r, radians; t_Δ metres) and
// the ego-motion T = [R | t] of its image,
//   R_Δ = I + A [r]x + B [r]x² = I + A [r]x + B (r rᵀ - θ² I),  θ² = |r|²,
//   A = sin θ / θ,  B = (1 - cos θ) / θ²   (from the half angle h = θ / 2; Taylor 1 - θ²/6 + θ⁴/120 and 1/2 - θ²/24 + θ⁴/720
//                                            below θ² = 1e-6, as the reference's so3_exp),
//   T^F(p) = exp(ΔT(p)) · T = [R_Δ R | R_Δ t + t_Δ].
// Backward, with G_R, g the gradients of R^F and t^F at p:
//   M = dL/dR_Δ = G_R Rᵀ + g tᵀ,   dL/dt_Δ = g,
//   dL/dR += R_Δᵀ G_R,  dL/dt += R_Δᵀ g   (summed over the pixels of the image),
//   dL/dr = A w + B ((M + Mᵀ) r - 2 tr(M) r) + 2 (A' r·w + B' (rᵀ M r - θ² tr M)) r,
// with w = (M₂₁ - M₁₂, M₀₂ - M₂₀, M₁₀ - M₀₁) and A' = dA/dθ², B' = dB/dθ²
// ((cos θ - A) / 2θ² and (A/2 - B) / θ², or the derivatives of the Taylor polynomials).
// One pass over the pixels each way, in place of the reference's per-pixel 3x3 matrix products,
// concatenations and their autograd graph.
//
// Vectorised along rows with at::vec::Vectorized (one lane per pixel); the interleaved (3, 4)
// pose of each pixel goes through a small lane-major buffer. The sums over pixels of dL/dR and
// dL/dt are taken per row (lanes reduced in a fixed order, in double) and then over the rows of
// each image in order, so results are bitwise identical for any thread count and on every run.
// Built once per CPU capability (see motion_field_pose_kernels.h).
#include "motion_field_pose_kernels.h"

#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>
#include <ATen/cpu/vec/vec.h>

#include <algorithm>
#include <vector>

#include "common/chunk_queue.h"

namespace asanet::cpu {
namespace CPU_CAPABILITY {
namespace {

//! Below this θ² the Rodrigues coefficients use their Taylor series (as the reference's so3_exp).
constexpr double kSmallAngleSquared = 1e-6;
//! Values of one pixel's pose (3, 4) and of its ego-motion gradient (dL/dR row-major, dL/dt).
constexpr int kPoseValues = 12;

template <typename S>
using Vec = at::vec::Vectorized<S>;

//! Rodrigues' coefficients A, B of θ² (and, for the backward, their derivatives A', B').
template <typename S>
struct Coefficients {
  Vec<S> a, b, da, db;
};

template <typename S, bool kDerivatives>
Coefficients<S> rodrigues_coefficients(const Vec<S>& theta_squared) {
  const Vec<S> one(S(1));
  const Vec<S> small = theta_squared < Vec<S>(S(kSmallAngleSquared));
  // The exact branch is evaluated away from θ = 0 (as the reference's), then blended out.
  const Vec<S> safe = Vec<S>::blendv(theta_squared, one, small);
  // Half-angle forms, free of the cancellation in 1 - cos θ (whose float32 round-off would reach
  // B by a few per cent near the Taylor threshold): A = sin h cos h / h, B = (sin h / h)² / 2.
  const Vec<S> half = Vec<S>(S(0.5)) * safe.sqrt();
  const Vec<S> sin_half = half.sin(), cos_half = half.cos();
  const Vec<S> sinc_half = sin_half / half;
  const Vec<S> squared = theta_squared * theta_squared;
  Coefficients<S> c;
  c.a = Vec<S>::blendv(sinc_half * cos_half, one - theta_squared / Vec<S>(S(6)) + squared / Vec<S>(S(120)), small);
  c.b = Vec<S>::blendv(Vec<S>(S(0.5)) * sinc_half * sinc_half,
                       Vec<S>(S(0.5)) - theta_squared / Vec<S>(S(24)) + squared / Vec<S>(S(720)), small);
  if (kDerivatives) {
    const Vec<S> cos = one - Vec<S>(S(2)) * sin_half * sin_half;
    c.da = Vec<S>::blendv((cos - c.a) / (Vec<S>(S(2)) * safe), Vec<S>(S(-1.0 / 6.0)) + theta_squared / Vec<S>(S(60)),
                          small);
    c.db = Vec<S>::blendv((c.a * Vec<S>(S(0.5)) - c.b) / safe, Vec<S>(S(-1.0 / 24.0)) + theta_squared / Vec<S>(S(360)),
                          small);
  }
  return c;
}

//! R_Δ = I + A [r]x + B (r rᵀ - θ² I), row-major.
template <typename S>
void delta_rotation(const Vec<S> (&r)[3], const Vec<S>& theta_squared, const Coefficients<S>& c, Vec<S> (&out)[9]) {
  const Vec<S> one(S(1));
  const Vec<S> ax = c.a * r[0], ay = c.a * r[1], az = c.a * r[2];
  const Vec<S> bxy = c.b * r[0] * r[1], bxz = c.b * r[0] * r[2], byz = c.b * r[1] * r[2];
  out[0] = one + c.b * (r[0] * r[0] - theta_squared);
  out[1] = bxy - az;
  out[2] = bxz + ay;
  out[3] = bxy + az;
  out[4] = one + c.b * (r[1] * r[1] - theta_squared);
  out[5] = byz - ax;
  out[6] = bxz - ay;
  out[7] = byz + ax;
  out[8] = one + c.b * (r[2] * r[2] - theta_squared);
}

//! The ego-motion of one image as broadcast lanes: R row-major (9), then t (3).
template <typename S>
void load_ego_motion(const S* pose, Vec<S> (&rotation)[9], Vec<S> (&translation)[3]) {
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) rotation[3 * i + j] = Vec<S>(pose[4 * i + j]);
    translation[i] = Vec<S>(pose[4 * i + 3]);
  }
}

//! Calls body(b, y) for every row of every image, in parallel over chunks of rows
//! (common/chunk_queue.h).
template <typename Body>
void for_each_row(int64_t batch, int64_t height, int64_t width, const Body& body) {
  const int64_t rows_per_chunk = std::max<int64_t>(1, 8192 / width);
  parallel_for_chunks(batch * height, rows_per_chunk, [&](ChunkQueue& chunks) {
    for (int64_t begin, end; chunks.next(begin, end);) {
      for (int64_t unit = begin; unit < end; ++unit) body(unit / height, unit % height);
    }
  });
}

template <typename S>
void forward_kernel(const at::Tensor& residual, const at::Tensor& src_T_tgt, const at::Tensor& pose) {
  const int64_t batch = residual.size(0), height = residual.size(2), width = residual.size(3);
  const int64_t plane = height * width;
  const S* residual_ptr = residual.const_data_ptr<S>();
  const S* ego_ptr = src_T_tgt.const_data_ptr<S>();
  S* pose_ptr = pose.mutable_data_ptr<S>();
  constexpr int64_t kLanes = Vec<S>::size();
  for_each_row(batch, height, width, [&](int64_t b, int64_t y) {
    Vec<S> rotation[9], translation[3];
    load_ego_motion(ego_ptr + b * kPoseValues, rotation, translation);
    const S* channels = residual_ptr + b * 6 * plane + y * width;
    S* out = pose_ptr + (b * plane + y * width) * kPoseValues;
    alignas(64) S lanes[kPoseValues][kLanes];
    for (int64_t x = 0; x < width; x += kLanes) {
      const int64_t count = std::min<int64_t>(kLanes, width - x);
      Vec<S> r[3], t_delta[3];
      for (int i = 0; i < 3; ++i) {
        r[i] = Vec<S>::loadu(channels + i * plane + x, count);
        t_delta[i] = Vec<S>::loadu(channels + (3 + i) * plane + x, count);
      }
      const Vec<S> theta_squared = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
      const Coefficients<S> c = rodrigues_coefficients<S, false>(theta_squared);
      Vec<S> delta[9];
      delta_rotation(r, theta_squared, c, delta);
      for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) {
          const Vec<S> value =
              delta[3 * i] * rotation[j] + delta[3 * i + 1] * rotation[3 + j] + delta[3 * i + 2] * rotation[6 + j];
          value.store(lanes[4 * i + j]);
        }
        const Vec<S> moved =
            delta[3 * i] * translation[0] + delta[3 * i + 1] * translation[1] + delta[3 * i + 2] * translation[2];
        (moved + t_delta[i]).store(lanes[4 * i + 3]);
      }
      for (int64_t lane = 0; lane < count; ++lane) {
        S* pixel = out + (x + lane) * kPoseValues;
        for (int k = 0; k < kPoseValues; ++k) pixel[k] = lanes[k][lane];
      }
    }
  });
}

//! The incoming gradient of the vector of pixels from x (count of them; the others 0), read
//! pixel-major (12 values a pixel) through `lanes`: G_R row-major and g.
template <typename S>
inline void load_pose_gradients(const S* incoming, int64_t x, int64_t count, S (&lanes)[kPoseValues][Vec<S>::size()],
                                Vec<S> (&g_rotation)[9], Vec<S> (&g_translation)[3]) {
  constexpr int64_t kLanes = Vec<S>::size();
  for (int64_t lane = 0; lane < kLanes; ++lane) {
    const S* pixel = incoming + (x + lane) * kPoseValues;
    for (int k = 0; k < kPoseValues; ++k) lanes[k][lane] = lane < count ? pixel[k] : S(0);
  }
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) g_rotation[3 * i + j] = Vec<S>::loadu(lanes[4 * i + j]);
    g_translation[i] = Vec<S>::loadu(lanes[4 * i + 3]);
  }
}

//! Adds the vector of pixels' share of dL/dR (9, row-major) and dL/dt (3) of the ego-motion to
//! ego_sums: dR(r)^T G_R and dR(r)^T g.
template <typename S>
inline void add_ego_motion_gradient(const Vec<S> (&r)[3], const Vec<S>& theta_squared, const Coefficients<S>& c,
                                    const Vec<S> (&g_rotation)[9], const Vec<S> (&g_translation)[3],
                                    Vec<S> (&ego_sums)[kPoseValues]) {
  Vec<S> delta[9];
  delta_rotation(r, theta_squared, c, delta);
  for (int k = 0; k < 3; ++k) {
    for (int j = 0; j < 3; ++j) {
      ego_sums[3 * k + j] = ego_sums[3 * k + j] + delta[k] * g_rotation[j] + delta[3 + k] * g_rotation[3 + j] +
                            delta[6 + k] * g_rotation[6 + j];
    }
    ego_sums[9 + k] = ego_sums[9 + k] + delta[k] * g_translation[0] + delta[3 + k] * g_translation[1] +
                      delta[6 + k] * g_translation[2];
  }
}

//! dL/dr, the gradient of the residual's rotation vector, of a vector of pixels, from
//! M = G_R R^T + g t^T (R, t: the ego-motion).
template <typename S>
inline void rotation_vector_gradient(const Vec<S> (&r)[3], const Vec<S>& theta_squared, const Coefficients<S>& c,
                                     const Vec<S> (&g_rotation)[9], const Vec<S> (&g_translation)[3],
                                     const Vec<S> (&rotation)[9], const Vec<S> (&translation)[3],
                                     Vec<S> (&grad_r)[3]) {
  Vec<S> m[9];  // M = G_R Rᵀ + g tᵀ
  for (int i = 0; i < 3; ++i) {
    for (int k = 0; k < 3; ++k) {
      m[3 * i + k] = g_rotation[3 * i] * rotation[3 * k] + g_rotation[3 * i + 1] * rotation[3 * k + 1] +
                     g_rotation[3 * i + 2] * rotation[3 * k + 2] + g_translation[i] * translation[k];
    }
  }
  const Vec<S> w[3] = {m[7] - m[5], m[2] - m[6], m[3] - m[1]};
  const Vec<S> trace = m[0] + m[4] + m[8];
  Vec<S> symmetric_r[3];  // (M + Mᵀ) r
  for (int i = 0; i < 3; ++i) {
    symmetric_r[i] = (m[3 * i] + m[i]) * r[0] + (m[3 * i + 1] + m[3 + i]) * r[1] + (m[3 * i + 2] + m[6 + i]) * r[2];
  }
  const Vec<S> r_dot_w = r[0] * w[0] + r[1] * w[1] + r[2] * w[2];
  const Vec<S> r_m_r = Vec<S>(S(0.5)) * (r[0] * symmetric_r[0] + r[1] * symmetric_r[1] + r[2] * symmetric_r[2]);
  const Vec<S> radial = Vec<S>(S(2)) * (c.da * r_dot_w + c.db * (r_m_r - theta_squared * trace));
  const Vec<S> two_trace = Vec<S>(S(2)) * trace;
  for (int i = 0; i < 3; ++i) grad_r[i] = c.a * w[i] + c.b * (symmetric_r[i] - two_trace * r[i]) + radial * r[i];
}

//! The ego-motion's (B, 3, 4) gradient from the row sums of each image, in row order.
template <typename S>
void sum_ego_motion_gradient(const std::vector<double>& row_sums, int64_t batch, int64_t height, S* grad_ego_ptr) {
  for (int64_t b = 0; b < batch; ++b) {
    for (int k = 0; k < kPoseValues; ++k) {
      double total = 0;
      for (int64_t y = 0; y < height; ++y) total += row_sums[(b * height + y) * kPoseValues + k];
      // k < 9: dL/dR[k / 3][k % 3] -> (k / 3, k % 3) of the (3, 4) gradient; k >= 9: dL/dt.
      const int64_t at = k < 9 ? 4 * (k / 3) + k % 3 : 4 * (k - 9) + 3;
      grad_ego_ptr[b * kPoseValues + at] = static_cast<S>(total);
    }
  }
}

template <typename S>
void backward_kernel(const at::Tensor& grad, const at::Tensor& residual, const at::Tensor& src_T_tgt,
                     const at::Tensor& grad_residual, const at::Tensor& grad_src_T_tgt) {
  const int64_t batch = residual.size(0), height = residual.size(2), width = residual.size(3);
  const int64_t plane = height * width;
  const S* grad_ptr = grad.const_data_ptr<S>();
  const S* residual_ptr = residual.const_data_ptr<S>();
  const S* ego_ptr = src_T_tgt.const_data_ptr<S>();
  S* grad_residual_ptr = grad_residual.defined() ? grad_residual.mutable_data_ptr<S>() : nullptr;
  const bool wants_ego_motion = grad_src_T_tgt.defined();
  // Per row: its pixels' dL/dR (9) and dL/dt (3), summed over the rows of each image below.
  std::vector<double> row_sums(wants_ego_motion ? batch * height * kPoseValues : 0);
  constexpr int64_t kLanes = Vec<S>::size();
  for_each_row(batch, height, width, [&](int64_t b, int64_t y) {
    Vec<S> rotation[9], translation[3];
    load_ego_motion(ego_ptr + b * kPoseValues, rotation, translation);
    const S* channels = residual_ptr + b * 6 * plane + y * width;
    const S* incoming = grad_ptr + (b * plane + y * width) * kPoseValues;
    S* grad_channels = grad_residual_ptr ? grad_residual_ptr + b * 6 * plane + y * width : nullptr;
    Vec<S> ego_sums[kPoseValues];
    for (auto& sum : ego_sums) sum = Vec<S>(S(0));
    alignas(64) S lanes[kPoseValues][kLanes];
    for (int64_t x = 0; x < width; x += kLanes) {
      const int64_t count = std::min<int64_t>(kLanes, width - x);
      Vec<S> g_rotation[9], g_translation[3];  // G_R row-major, g
      load_pose_gradients(incoming, x, count, lanes, g_rotation, g_translation);
      Vec<S> r[3];
      for (int i = 0; i < 3; ++i) r[i] = Vec<S>::loadu(channels + i * plane + x, count);
      const Vec<S> theta_squared = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
      const Coefficients<S> c = rodrigues_coefficients<S, true>(theta_squared);
      if (wants_ego_motion) add_ego_motion_gradient(r, theta_squared, c, g_rotation, g_translation, ego_sums);
      if (grad_channels == nullptr) continue;
      Vec<S> grad_r[3];
      rotation_vector_gradient(r, theta_squared, c, g_rotation, g_translation, rotation, translation, grad_r);
      for (int i = 0; i < 3; ++i) {
        grad_r[i].store(grad_channels + i * plane + x, count);
        g_translation[i].store(grad_channels + (3 + i) * plane + x, count);
      }
    }
    if (wants_ego_motion) {
      double* sums = row_sums.data() + (b * height + y) * kPoseValues;
      for (int k = 0; k < kPoseValues; ++k) {
        ego_sums[k].store(lanes[k]);
        double total = 0;
        for (int64_t lane = 0; lane < kLanes; ++lane) total += lanes[k][lane];
        sums[k] = total;
      }
    }
  });
  if (wants_ego_motion) sum_ego_motion_gradient(row_sums, batch, height, grad_src_T_tgt.mutable_data_ptr<S>());
}

void motion_field_pose_forward(const at::Tensor& residual, const at::Tensor& src_T_tgt, const at::Tensor& pose) {
  AT_DISPATCH_FLOATING_TYPES(residual.scalar_type(), "asanet::motion_field_pose",
                             [&] { forward_kernel<scalar_t>(residual, src_T_tgt, pose); });
}

void motion_field_pose_backward(const at::Tensor& grad, const at::Tensor& residual, const at::Tensor& src_T_tgt,
                                const at::Tensor& grad_residual, const at::Tensor& grad_src_T_tgt) {
  AT_DISPATCH_FLOATING_TYPES(residual.scalar_type(), "asanet::motion_field_pose_backward", [&] {
    backward_kernel<scalar_t>(grad, residual, src_T_tgt, grad_residual, grad_src_T_tgt);
  });
}

}  // namespace

MotionFieldPoseKernels motion_field_pose_kernels() { return {&motion_field_pose_forward, &motion_field_pose_backward}; }

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu
