// Entry points of the geometric_error CPU kernels (docs/operators.md#geometric_error, paper eq. 5),
// built once per CPU capability like ssim_kernels.h; csrc/ops/cpu/geometric_error.cpp checks the
// inputs, allocates the outputs and calls the copy for this CPU (cpu/kernel_tables.h).
//
// z, interpolated_depth: (B, 1, H, W) CPU tensors of one floating dtype whose image planes are
// contiguous (batch stride free, so that a channel slice such as warped[:, 3:4] is read in place).
// forward  -> error (B, 1, H, W) contiguous.
// backward <- grad (B, 1, H, W) contiguous; -> grad_z, grad_interpolated_depth (B, 1, H, W)
//             contiguous, each only if defined.
#pragma once

#include <ATen/core/Tensor.h>

namespace asanet::cpu {

struct GeometricErrorKernels {
  void (*forward)(const at::Tensor& z, const at::Tensor& interpolated_depth, const at::Tensor& error);
  void (*backward)(const at::Tensor& grad, const at::Tensor& z, const at::Tensor& interpolated_depth,
                   const at::Tensor& grad_z, const at::Tensor& grad_interpolated_depth);
};

namespace DEFAULT {
GeometricErrorKernels geometric_error_kernels();
}  // namespace DEFAULT
#ifdef ASANET_HAVE_AVX2_UNIT
namespace AVX2 {
GeometricErrorKernels geometric_error_kernels();
}  // namespace AVX2
#endif

}  // namespace asanet::cpu
