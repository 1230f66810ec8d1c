// The kernel tables of csrc/ops/cpu/vectorized/, one per kernels file, and the copy of each that
// runs on this CPU: the one place that names them. For each table: the builds CMakeLists.txt makes
// of it (the generic and the AVX2 one; the AVX-512 one too for the kernels in
// ASANET_OPS_AVX512_KERNELS), the function the op files call for the chosen copy
// (<table>_kernels_for_this_cpu, chosen once, on the first call: common/cpu_dispatch.h), and its
// registration under the name asanet._C.kernel_builds() reports it by (common/kernel_builds.h).
// The ssim table serves both ssim.cpp and photometric_error.cpp.
//
// Built without vector flags: include it only from csrc/ops/cpu/*.cpp (common/cpu_dispatch.h).
#pragma once

#include "common/cpu_dispatch.h"
#include "common/kernel_builds.h"
#include "cpu/vectorized/auto_select_kernels.h"
#include "cpu/vectorized/geometric_error_kernels.h"
#include "cpu/vectorized/inverse_warp_kernels.h"
#include "cpu/vectorized/motion_field_pose_kernels.h"
#include "cpu/vectorized/ssim_kernels.h"

namespace asanet::cpu {

inline KernelBuilds<AutoSelectKernels> auto_select_builds() {
  return ASANET_KERNEL_BUILDS_WITH_AVX512(auto_select_kernels);
}
inline KernelBuilds<GeometricErrorKernels> geometric_error_builds() {
  return ASANET_KERNEL_BUILDS(geometric_error_kernels);
}
inline KernelBuilds<WarpKernels> warp_builds() { return ASANET_KERNEL_BUILDS_WITH_AVX512(warp_kernels); }
inline KernelBuilds<MotionFieldPoseKernels> motion_field_pose_builds() {
  return ASANET_KERNEL_BUILDS(motion_field_pose_kernels);
}
inline KernelBuilds<SsimKernels> ssim_builds() { return ASANET_KERNEL_BUILDS_WITH_AVX512(ssim_kernels); }

inline const AutoSelectKernels& auto_select_kernels_for_this_cpu() { return chosen_kernels(auto_select_builds()); }
inline const GeometricErrorKernels& geometric_error_kernels_for_this_cpu() {
  return chosen_kernels(geometric_error_builds());
}
inline const WarpKernels& warp_kernels_for_this_cpu() { return chosen_kernels(warp_builds()); }
inline const MotionFieldPoseKernels& motion_field_pose_kernels_for_this_cpu() {
  return chosen_kernels(motion_field_pose_builds());
}
inline const SsimKernels& ssim_kernels_for_this_cpu() { return chosen_kernels(ssim_builds()); }

// Inline variables: one registration each for the whole module, whichever op files include this.
inline const KernelTableRegistration auto_select_table("auto_select",
                                                       [] { return chosen_build(auto_select_builds()); });
inline const KernelTableRegistration geometric_error_table("geometric_error",
                                                           [] { return chosen_build(geometric_error_builds()); });
inline const KernelTableRegistration inverse_warp_table("inverse_warp", [] { return chosen_build(warp_builds()); });
inline const KernelTableRegistration motion_field_pose_table("motion_field_pose",
                                                             [] { return chosen_build(motion_field_pose_builds()); });
inline const KernelTableRegistration ssim_table("ssim", [] { return chosen_build(ssim_builds()); });

}  // namespace asanet::cpu
