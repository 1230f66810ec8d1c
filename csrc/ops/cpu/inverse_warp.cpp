// CPU kernels of asanet::inverse_warp and asanet::inverse_warp_backward (SPEC §3.1, paper eq. 1-2).
//
// Forward, per target pixel p = (u, v, 1):  X = depth(p) K^-1 p,  X' = R(p) X + t(p),
// z = max(X'_z, 1e-3),  (u', v') = (K X')_xy / z,  warped = bilinear(src, u', v').
// One pass over the pixels, parallel over rows; every output element is written by exactly one
// thread, so the result does not depend on the thread count.
//
// Backward recomputes the geometry (cheaper than saving it) and applies the chain rule by hand.
// Deterministic by construction:
//  - grad_depth and a per-pixel grad_src_T_tgt are written per pixel;
//  - a global pose's gradient is summed per row (fixed partition, double accumulators) and the
//    row sums are added in row order;
//  - grad_src is a scatter: each batch element is one task that visits its pixels in order.
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>
#include <torch/library.h>

#include <array>
#include <cmath>
#include <limits>
#include <vector>

#include "common/bilinear.h"

namespace asanet {
namespace {

constexpr double kMinDepth = 1e-3;

bool is_border(c10::string_view padding_mode) {
  TORCH_CHECK(padding_mode == "border" || padding_mode == "zeros",
              "inverse_warp: padding_mode must be 'border' or 'zeros', got '", std::string(padding_mode), "'");
  return padding_mode == "border";
}

// K and K^-1 of one batch element, row-major, inverted in double precision.
template <typename scalar_t>
struct Intrinsics {
  scalar_t k[9];
  scalar_t k_inv[9];
};

// K is (3, 3) (shared by the batch) or (B, 3, 3).
template <typename scalar_t>
std::vector<Intrinsics<scalar_t>> load_intrinsics(const at::Tensor& K, int64_t batch) {
  const at::Tensor k_double = K.to(at::kDouble).expand({batch, 3, 3}).contiguous();
  const at::Tensor k_inv = at::linalg_inv(k_double).contiguous();
  std::vector<Intrinsics<scalar_t>> result(batch);
  const double* k_ptr = k_double.data_ptr<double>();
  const double* inv_ptr = k_inv.data_ptr<double>();
  for (int64_t b = 0; b < batch; ++b) {
    for (int i = 0; i < 9; ++i) {
      result[b].k[i] = static_cast<scalar_t>(k_ptr[b * 9 + i]);
      result[b].k_inv[i] = static_cast<scalar_t>(inv_ptr[b * 9 + i]);
    }
  }
  return result;
}

// The geometry of one target pixel.
template <typename scalar_t>
struct PixelGeometry {
  scalar_t ray[3];      // K^-1 p
  scalar_t point[3];    // X = depth * ray, target camera
  scalar_t point_src[3];  // X' = R X + t, source camera
  scalar_t projected[2];  // (K X')_xy
  scalar_t z_unclamped;   // X'_z
  scalar_t z;             // max(X'_z, 1e-3)
  scalar_t u_src;
  scalar_t v_src;
};

template <typename scalar_t>
inline PixelGeometry<scalar_t> pixel_geometry(const Intrinsics<scalar_t>& K, const scalar_t* pose,
                                              scalar_t depth, int64_t u, int64_t v) {
  PixelGeometry<scalar_t> g;
  const scalar_t pu = static_cast<scalar_t>(u), pv = static_cast<scalar_t>(v);
  for (int i = 0; i < 3; ++i) {
    g.ray[i] = K.k_inv[3 * i] * pu + K.k_inv[3 * i + 1] * pv + K.k_inv[3 * i + 2];
    g.point[i] = depth * g.ray[i];
  }
  for (int i = 0; i < 3; ++i) {
    g.point_src[i] = pose[4 * i] * g.point[0] + pose[4 * i + 1] * g.point[1] +
                     pose[4 * i + 2] * g.point[2] + pose[4 * i + 3];
  }
  for (int i = 0; i < 2; ++i) {
    g.projected[i] = K.k[3 * i] * g.point_src[0] + K.k[3 * i + 1] * g.point_src[1] +
                     K.k[3 * i + 2] * g.point_src[2];
  }
  g.z_unclamped = g.point_src[2];
  const scalar_t min_depth = static_cast<scalar_t>(kMinDepth);
  // NaN stays NaN: the comparison is false.
  g.z = g.z_unclamped < min_depth ? min_depth : g.z_unclamped;
  g.u_src = g.projected[0] / g.z;
  g.v_src = g.projected[1] / g.z;
  return g;
}

struct WarpShape {
  int64_t batch, channels, height, width;
  bool per_pixel_pose;
  int64_t plane() const { return height * width; }
};

template <typename scalar_t>
inline const scalar_t* pose_of(const scalar_t* pose, const WarpShape& s, int64_t b, int64_t pixel) {
  return s.per_pixel_pose ? pose + (b * s.plane() + pixel) * 12 : pose + b * 12;
}

// Shapes are checked here too (not only in Python) so that a direct torch.ops call with bad
// shapes raises instead of reading out of bounds.
WarpShape warp_shape(const at::Tensor& src, const at::Tensor& depth, const at::Tensor& K,
                     const at::Tensor& src_T_tgt) {
  TORCH_CHECK(src.dim() == 4 && src.size(2) >= 2 && src.size(3) >= 2,
              "inverse_warp: src must be (B, C, H, W) with H, W >= 2, got ", src.sizes());
  const int64_t batch = src.size(0), height = src.size(2), width = src.size(3);
  TORCH_CHECK(depth.sizes() == at::IntArrayRef({batch, 1, height, width}),
              "inverse_warp: depth must be (B, 1, H, W) like src, got ", depth.sizes());
  TORCH_CHECK((K.dim() == 2 && K.size(0) == 3 && K.size(1) == 3) ||
                  K.sizes() == at::IntArrayRef({batch, 3, 3}),
              "inverse_warp: K must be (3, 3) or (B, 3, 3), got ", K.sizes());
  const bool per_pixel = src_T_tgt.dim() == 5;
  TORCH_CHECK(src_T_tgt.sizes() == at::IntArrayRef({batch, 3, 4}) ||
                  src_T_tgt.sizes() == at::IntArrayRef({batch, height, width, 3, 4}),
              "inverse_warp: src_T_tgt must be (B, 3, 4) or (B, H, W, 3, 4), got ", src_T_tgt.sizes());
  TORCH_CHECK(depth.scalar_type() == src.scalar_type() && K.scalar_type() == src.scalar_type() &&
                  src_T_tgt.scalar_type() == src.scalar_type(),
              "inverse_warp: all inputs must share the dtype of src");
  return {batch, src.size(1), height, width, per_pixel};
}

template <typename scalar_t>
void inverse_warp_forward_kernel(const at::Tensor& src, const at::Tensor& depth, const at::Tensor& K,
                                 const at::Tensor& src_T_tgt, bool border, at::Tensor& warped,
                                 at::Tensor& coords, at::Tensor& z_out, at::Tensor& valid) {
  const WarpShape s = warp_shape(src, depth, K, src_T_tgt);
  const auto intrinsics = load_intrinsics<scalar_t>(K, s.batch);
  const scalar_t* src_ptr = src.data_ptr<scalar_t>();
  const scalar_t* depth_ptr = depth.data_ptr<scalar_t>();
  const scalar_t* pose_ptr = src_T_tgt.data_ptr<scalar_t>();
  scalar_t* warped_ptr = warped.data_ptr<scalar_t>();
  scalar_t* coords_ptr = coords.data_ptr<scalar_t>();
  scalar_t* z_ptr = z_out.data_ptr<scalar_t>();
  scalar_t* valid_ptr = valid.data_ptr<scalar_t>();
  const int64_t plane = s.plane();
  const scalar_t max_u = static_cast<scalar_t>(s.width - 1), max_v = static_cast<scalar_t>(s.height - 1);
  const scalar_t min_depth = static_cast<scalar_t>(kMinDepth);
  const scalar_t nan = std::numeric_limits<scalar_t>::quiet_NaN();

  at::parallel_for(0, s.batch * s.height, 1, [&](int64_t row_begin, int64_t row_end) {
    for (int64_t row = row_begin; row < row_end; ++row) {
      const int64_t b = row / s.height, v = row % s.height;
      for (int64_t u = 0; u < s.width; ++u) {
        const int64_t pixel = v * s.width + u;
        const auto g = pixel_geometry(intrinsics[b], pose_of(pose_ptr, s, b, pixel),
                                      depth_ptr[b * plane + pixel], u, v);
        coords_ptr[(b * 2) * plane + pixel] = g.u_src;
        coords_ptr[(b * 2 + 1) * plane + pixel] = g.v_src;
        z_ptr[b * plane + pixel] = g.z;
        valid_ptr[b * plane + pixel] =
            (g.z_unclamped > min_depth && g.u_src >= 0 && g.u_src <= max_u && g.v_src >= 0 && g.v_src <= max_v)
                ? scalar_t(1) : scalar_t(0);

        const auto taps = bilinear_taps(g.u_src, g.v_src, s.width, s.height, border);
        const int64_t x1 = taps.x0 + 1, y1 = taps.y0 + 1;
        const bool in_x0 = inside(taps.x0, s.width), in_x1 = inside(x1, s.width);
        const bool in_y0 = inside(taps.y0, s.height), in_y1 = inside(y1, s.height);
        const scalar_t w00 = (1 - taps.wx1) * (1 - taps.wy1), w01 = taps.wx1 * (1 - taps.wy1);
        const scalar_t w10 = (1 - taps.wx1) * taps.wy1, w11 = taps.wx1 * taps.wy1;
        for (int64_t c = 0; c < s.channels; ++c) {
          const scalar_t* channel = src_ptr + (b * s.channels + c) * plane;
          scalar_t value = taps.finite ? scalar_t(0) : nan;
          if (in_y0) {
            if (in_x0) value += w00 * channel[taps.y0 * s.width + taps.x0];
            if (in_x1) value += w01 * channel[taps.y0 * s.width + x1];
          }
          if (in_y1) {
            if (in_x0) value += w10 * channel[y1 * s.width + taps.x0];
            if (in_x1) value += w11 * channel[y1 * s.width + x1];
          }
          warped_ptr[(b * s.channels + c) * plane + pixel] = value;
        }
      }
    }
  });
}

std::tuple<at::Tensor, at::Tensor, at::Tensor, at::Tensor> inverse_warp_cpu(
    const at::Tensor& src_in, const at::Tensor& depth_in, const at::Tensor& K_in,
    const at::Tensor& src_T_tgt_in, c10::string_view padding_mode) {
  const bool border = is_border(padding_mode);
  const at::Tensor src = src_in.contiguous(), depth = depth_in.contiguous();
  const at::Tensor K = K_in.contiguous(), src_T_tgt = src_T_tgt_in.contiguous();
  const int64_t batch = src.size(0), height = src.size(2), width = src.size(3);
  at::Tensor warped = at::empty_like(src);
  at::Tensor coords = at::empty({batch, 2, height, width}, src.options());
  at::Tensor z = at::empty({batch, 1, height, width}, src.options());
  at::Tensor valid = at::empty({batch, 1, height, width}, src.options());
  AT_DISPATCH_FLOATING_TYPES(src.scalar_type(), "asanet::inverse_warp", [&] {
    inverse_warp_forward_kernel<scalar_t>(src, depth, K, src_T_tgt, border, warped, coords, z, valid);
  });
  return {warped, coords, z, valid};
}

template <typename scalar_t>
void inverse_warp_backward_kernel(const at::Tensor& grad_warped, const at::Tensor& grad_coords,
                                  const at::Tensor& grad_z, const at::Tensor& src, const at::Tensor& depth,
                                  const at::Tensor& K, const at::Tensor& src_T_tgt, bool border,
                                  bool need_src, bool need_depth, bool need_pose, at::Tensor& grad_src,
                                  at::Tensor& grad_depth, at::Tensor& grad_pose) {
  const WarpShape s = warp_shape(src, depth, K, src_T_tgt);
  const auto intrinsics = load_intrinsics<scalar_t>(K, s.batch);
  const int64_t plane = s.plane();
  const scalar_t* src_ptr = src.data_ptr<scalar_t>();
  const scalar_t* depth_ptr = depth.data_ptr<scalar_t>();
  const scalar_t* pose_ptr = src_T_tgt.data_ptr<scalar_t>();
  const scalar_t* gw_ptr = grad_warped.data_ptr<scalar_t>();
  const scalar_t* gc_ptr = grad_coords.data_ptr<scalar_t>();
  const scalar_t* gz_ptr = grad_z.data_ptr<scalar_t>();
  const scalar_t min_depth = static_cast<scalar_t>(kMinDepth);
  const scalar_t nan = std::numeric_limits<scalar_t>::quiet_NaN();
  const bool need_geometry = need_depth || need_pose;

  // Per-row partial sums of a global pose's 12 gradient entries, added in row order below.
  const bool global_pose = need_pose && !s.per_pixel_pose;
  std::vector<double> row_sums(global_pose ? s.batch * s.height * 12 : 0, 0.0);
  scalar_t* grad_src_ptr = need_src ? grad_src.data_ptr<scalar_t>() : nullptr;
  scalar_t* grad_depth_ptr = need_depth ? grad_depth.data_ptr<scalar_t>() : nullptr;
  scalar_t* grad_pose_ptr = need_pose ? grad_pose.data_ptr<scalar_t>() : nullptr;

  // The scatter into grad_src may hit any row of its batch element, so each batch element is one
  // task that visits its pixels in order: race-free and independent of the thread count.
  at::parallel_for(0, s.batch, 1, [&](int64_t batch_begin, int64_t batch_end) {
    for (int64_t b = batch_begin; b < batch_end; ++b) {
      if (need_src) std::fill(grad_src_ptr + b * s.channels * plane, grad_src_ptr + (b + 1) * s.channels * plane, scalar_t(0));
      for (int64_t v = 0; v < s.height; ++v) {
        double* row_sum = global_pose ? row_sums.data() + (b * s.height + v) * 12 : nullptr;
        for (int64_t u = 0; u < s.width; ++u) {
          const int64_t pixel = v * s.width + u;
          const scalar_t* pose = pose_of(pose_ptr, s, b, pixel);
          const auto g = pixel_geometry(intrinsics[b], pose, depth_ptr[b * plane + pixel], u, v);
          const auto taps = bilinear_taps(g.u_src, g.v_src, s.width, s.height, border);
          const int64_t x1 = taps.x0 + 1, y1 = taps.y0 + 1;
          const bool in_x0 = inside(taps.x0, s.width), in_x1 = inside(x1, s.width);
          const bool in_y0 = inside(taps.y0, s.height), in_y1 = inside(y1, s.height);
          const int64_t i00 = taps.y0 * s.width + taps.x0, i01 = i00 + 1;
          const int64_t i10 = i00 + s.width, i11 = i10 + 1;
          const bool t00 = in_y0 && in_x0, t01 = in_y0 && in_x1, t10 = in_y1 && in_x0, t11 = in_y1 && in_x1;
          const scalar_t w00 = (1 - taps.wx1) * (1 - taps.wy1), w01 = taps.wx1 * (1 - taps.wy1);
          const scalar_t w10 = (1 - taps.wx1) * taps.wy1, w11 = taps.wx1 * taps.wy1;

          // Scatter into the source and d(loss)/d(u', v') from the bilinear sample.
          scalar_t grad_u = 0, grad_v = 0;
          for (int64_t c = 0; c < s.channels; ++c) {
            const int64_t offset = (b * s.channels + c) * plane;
            const scalar_t grad = gw_ptr[offset + pixel];
            if (need_src && taps.finite) {
              scalar_t* out = grad_src_ptr + offset;
              if (t00) out[i00] += grad * w00;
              if (t01) out[i01] += grad * w01;
              if (t10) out[i10] += grad * w10;
              if (t11) out[i11] += grad * w11;
            }
            if (need_geometry && taps.finite) {
              const scalar_t* channel = src_ptr + offset;
              const scalar_t v00 = t00 ? channel[i00] : scalar_t(0), v01 = t01 ? channel[i01] : scalar_t(0);
              const scalar_t v10 = t10 ? channel[i10] : scalar_t(0), v11 = t11 ? channel[i11] : scalar_t(0);
              grad_u += grad * ((v01 - v00) * (1 - taps.wy1) + (v11 - v10) * taps.wy1);
              grad_v += grad * ((v10 - v00) * (1 - taps.wx1) + (v11 - v01) * taps.wx1);
            }
          }
          if (!need_geometry) continue;
          if (taps.finite) {
            grad_u *= taps.dx_dcoord;
            grad_v *= taps.dy_dcoord;
          } else {
            grad_u = grad_v = nan;
          }
          grad_u += gc_ptr[(b * 2) * plane + pixel];
          grad_v += gc_ptr[(b * 2 + 1) * plane + pixel];

          // (u', v') = P_xy / z with P = K X', z = max(X'_z, 1e-3).
          const scalar_t inv_z = scalar_t(1) / g.z;
          const scalar_t grad_px = grad_u * inv_z, grad_py = grad_v * inv_z;
          scalar_t grad_zc = gz_ptr[b * plane + pixel] - (grad_u * g.u_src + grad_v * g.v_src) * inv_z;
          // torch.clamp passes the gradient where the input is >= the bound.
          if (!(g.z_unclamped >= min_depth)) grad_zc = std::isnan(g.z_unclamped) ? nan : scalar_t(0);
          const scalar_t* k = intrinsics[b].k;
          scalar_t grad_point_src[3];
          for (int i = 0; i < 3; ++i) grad_point_src[i] = k[i] * grad_px + k[3 + i] * grad_py;
          grad_point_src[2] += grad_zc;

          if (need_depth) {
            // X' = R X + t, X = depth * ray: d/d(depth) = (R^T g) . ray
            scalar_t grad_d = 0;
            for (int j = 0; j < 3; ++j) {
              const scalar_t grad_point_j = pose[j] * grad_point_src[0] + pose[4 + j] * grad_point_src[1] +
                                            pose[8 + j] * grad_point_src[2];
              grad_d += grad_point_j * g.ray[j];
            }
            grad_depth_ptr[b * plane + pixel] = grad_d;
          }
          if (need_pose) {
            if (s.per_pixel_pose) {
              scalar_t* out = grad_pose_ptr + (b * plane + pixel) * 12;
              for (int i = 0; i < 3; ++i) {
                for (int j = 0; j < 3; ++j) out[4 * i + j] = grad_point_src[i] * g.point[j];
                out[4 * i + 3] = grad_point_src[i];
              }
            } else {
              for (int i = 0; i < 3; ++i) {
                for (int j = 0; j < 3; ++j) row_sum[4 * i + j] += static_cast<double>(grad_point_src[i] * g.point[j]);
                row_sum[4 * i + 3] += static_cast<double>(grad_point_src[i]);
              }
            }
          }
        }
      }
    }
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

std::tuple<at::Tensor, at::Tensor, at::Tensor> inverse_warp_backward_cpu(
    const at::Tensor& grad_warped_in, const at::Tensor& grad_coords_in, const at::Tensor& grad_z_in,
    const at::Tensor& src_in, const at::Tensor& depth_in, const at::Tensor& K_in,
    const at::Tensor& src_T_tgt_in, c10::string_view padding_mode, std::array<bool, 3> output_mask) {
  const bool border = is_border(padding_mode);
  const at::Tensor src = src_in.contiguous(), depth = depth_in.contiguous();
  const at::Tensor K = K_in.contiguous(), src_T_tgt = src_T_tgt_in.contiguous();
  const at::Tensor grad_warped = grad_warped_in.contiguous(), grad_coords = grad_coords_in.contiguous();
  const at::Tensor grad_z = grad_z_in.contiguous();
  const WarpShape shape = warp_shape(src, depth, K, src_T_tgt);
  TORCH_CHECK(grad_warped.sizes() == src.sizes() &&
                  grad_coords.sizes() == at::IntArrayRef({shape.batch, 2, shape.height, shape.width}) &&
                  grad_z.sizes() == depth.sizes(),
              "inverse_warp_backward: gradients must have the shapes of warped, coords and z");
  const auto [need_src, need_depth, need_pose] = output_mask;
  at::Tensor grad_src = need_src ? at::empty_like(src) : at::empty({0}, src.options());
  at::Tensor grad_depth = need_depth ? at::empty_like(depth) : at::empty({0}, src.options());
  at::Tensor grad_pose = need_pose ? at::empty_like(src_T_tgt) : at::empty({0}, src.options());
  if (need_src || need_depth || need_pose) {
    AT_DISPATCH_FLOATING_TYPES(src.scalar_type(), "asanet::inverse_warp_backward", [&] {
      inverse_warp_backward_kernel<scalar_t>(grad_warped, grad_coords, grad_z, src, depth, K, src_T_tgt, border,
                                             need_src, need_depth, need_pose, grad_src, grad_depth, grad_pose);
    });
  }
  return {grad_src, grad_depth, grad_pose};
}

}  // namespace

TORCH_LIBRARY_IMPL(asanet, CPU, m) {
  m.impl("inverse_warp", &inverse_warp_cpu);
  m.impl("inverse_warp_backward", &inverse_warp_backward_cpu);
}

}  // namespace asanet
