// Entry points of the SSIM and photometric-error CPU kernels (docs/operators.md#ssim,
// docs/operators.md#photometric_error).
//
// ssim_kernels.cpp is compiled once per CPU capability (CMakeLists.txt: a generic copy with
// CPU_CAPABILITY=DEFAULT and, on x86-64, an AVX2 + FMA copy with CPU_CAPABILITY=AVX2 and an
// AVX-512 copy with CPU_CAPABILITY=AVX512); each copy defines ssim_kernels() in its own
// namespace. cpu/kernel_tables.h picks the copy for this CPU (ssim_kernels_for_this_cpu), which
// csrc/ops/cpu/ssim.cpp and photometric_error.cpp call through.
//
// All tensors are contiguous (photometric_error's pred and target: rows contiguous, batch and
// channel strides free), on the CPU, of one floating dtype (float32 or float64), already
// checked by the op wrappers; outputs are preallocated and fully overwritten (an undefined
// gradient output is skipped):
//   ssim_forward:                x, y (B, C, H, W), H, W >= 2          -> ssim (B, C, H, W)
//   ssim_backward:               grad, x, y (B, C, H, W)               -> grad_x, grad_y (B, C, H, W)
//   photometric_error_forward:   pred, target (B, C, H, W), C >= 1     -> error (B, 1, H, W)
//   photometric_error_backward:  grad (B, 1, H, W), pred, target       -> grad_pred, grad_target
//                                                                         (B, C, H, W)
#pragma once

#include <ATen/core/Tensor.h>

namespace asanet::cpu {

struct SsimKernels {
  void (*ssim_forward)(const at::Tensor& x, const at::Tensor& y, const at::Tensor& ssim);
  void (*ssim_backward)(const at::Tensor& grad, const at::Tensor& x, const at::Tensor& y,
                        const at::Tensor& grad_x, const at::Tensor& grad_y);
  void (*photometric_error_forward)(const at::Tensor& pred, const at::Tensor& target, double alpha,
                                    const at::Tensor& error);
  void (*photometric_error_backward)(const at::Tensor& grad, const at::Tensor& pred,
                                     const at::Tensor& target, double alpha,
                                     const at::Tensor& grad_pred, const at::Tensor& grad_target);
};

namespace DEFAULT {
SsimKernels ssim_kernels();
}  // namespace DEFAULT
#ifdef ASANET_HAVE_AVX2_UNIT
namespace AVX2 {
SsimKernels ssim_kernels();
}  // namespace AVX2
#endif
#ifdef ASANET_HAVE_AVX512_UNIT
namespace AVX512 {
SsimKernels ssim_kernels();
}  // namespace AVX512
#endif

}  // namespace asanet::cpu
