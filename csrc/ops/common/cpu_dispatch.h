// Run-time choice between the generic, AVX2 and AVX-512 builds of the kernels in
// csrc/ops/cpu/vectorized/.
//
// CMakeLists.txt compiles every vectorized/*.cpp twice: with CPU_CAPABILITY=DEFAULT, and on x86-64
// with CPU_CAPABILITY=AVX2 and -mavx2 -mfma (some also a third time, with CPU_CAPABILITY=AVX512).
// Each copy lives in its own namespace (asanet::cpu::DEFAULT / AVX2 / AVX512) and hands out its
// kernels as a table of function pointers from a factory function (e.g. warp_kernels()), declared
// for every build by the kernels' header (cpu/vectorized/<op>_kernels.h). cpu/kernel_tables.h
// names every table's builds, picks the copy for this CPU once (chosen_kernels) and registers the
// choice under the table's name for asanet._C.kernel_builds() (common/kernel_builds.h):
//   inline KernelBuilds<WarpKernels> warp_builds() { return ASANET_KERNEL_BUILDS_WITH_AVX512(warp_kernels); }
//   inline const WarpKernels& warp_kernels_for_this_cpu() { return chosen_kernels(warp_builds()); }
#pragma once

// The choice must run on every CPU: an inline function of a unit built with AVX2 flags may be
// the copy the linker keeps for every unit.
#ifdef CPU_CAPABILITY
#error "common/cpu_dispatch.h is built without vector flags: include it only from csrc/ops/cpu/*.cpp"
#endif

#include <ATen/Context.h>

#include <string>

#include "common/kernel_builds.h"

namespace asanet::cpu {

//! True when the AVX2 copies were built, the CPU has AVX2 and FMA, and ATen's own capability
//! allows them (so ATEN_CPU_CAPABILITY=default also selects the generic copies).
inline bool cpu_runs_avx2_kernels() {
#ifdef ASANET_HAVE_AVX2_UNIT
  __builtin_cpu_init();
  if (!__builtin_cpu_supports("avx2") || !__builtin_cpu_supports("fma")) {
    return false;
  }
  const std::string capability = at::get_cpu_capability();
  return capability == "AVX2" || capability == "AVX512";
#else
  return false;
#endif
}

//! True when the AVX-512 copies were built (csrc/ops/cpu/vectorized/ kernels listed in
//! CMakeLists.txt), the CPU runs them and ATen's own capability is AVX512
//! (ATEN_CPU_CAPABILITY=avx2 selects the AVX2 copies instead).
inline bool cpu_runs_avx512_kernels() {
#ifdef ASANET_HAVE_AVX512_UNIT
  __builtin_cpu_init();
  if (!cpu_runs_avx2_kernels() || !__builtin_cpu_supports("avx512f") || !__builtin_cpu_supports("avx512bw") ||
      !__builtin_cpu_supports("avx512vl") || !__builtin_cpu_supports("avx512dq")) {
    return false;
  }
  return at::get_cpu_capability() == "AVX512";
#else
  return false;
#endif
}

//! The copies of one kernel table that CMakeLists.txt built: the generic one always, the AVX2
//! one on x86-64, the AVX-512 one for the kernels in ASANET_OPS_AVX512_KERNELS; nullptr where
//! there is none. Written by ASANET_KERNEL_BUILDS / ASANET_KERNEL_BUILDS_WITH_AVX512.
template <typename Kernels>
struct KernelBuilds {
  Kernels (*generic)();
  Kernels (*avx2)() = nullptr;
  Kernels (*avx512)() = nullptr;
};

//! The name of the copy for this CPU (that of the namespace it lives in): "AVX512" where built
//! and cpu_runs_avx512_kernels(), else "AVX2" where built and cpu_runs_avx2_kernels(), else
//! "DEFAULT", the generic one.
template <typename Kernels>
const char* chosen_build(const KernelBuilds<Kernels>& builds) {
  if (builds.avx512 != nullptr && cpu_runs_avx512_kernels()) return "AVX512";
  if (builds.avx2 != nullptr && cpu_runs_avx2_kernels()) return "AVX2";
  return "DEFAULT";
}

//! The copy for this CPU, the one chosen_build() names.
template <typename Kernels>
Kernels choose_kernels(const KernelBuilds<Kernels>& builds) {
  const std::string build = chosen_build(builds);
  if (build == "AVX512") return builds.avx512();
  if (build == "AVX2") return builds.avx2();
  return builds.generic();
}

//! The copy of the table Kernels for this CPU, chosen on the first call (thread-safe) from
//! `builds`: there is one table of each type, so later calls pass the same builds.
template <typename Kernels>
const Kernels& chosen_kernels(const KernelBuilds<Kernels>& builds) {
  static const Kernels kernels = choose_kernels(builds);
  return kernels;
}

}  // namespace asanet::cpu

#ifdef ASANET_HAVE_AVX2_UNIT
#define ASANET_AVX2_BUILD(factory) &::asanet::cpu::AVX2::factory
#else
#define ASANET_AVX2_BUILD(factory) nullptr
#endif
#ifdef ASANET_HAVE_AVX512_UNIT
#define ASANET_AVX512_BUILD(factory) &::asanet::cpu::AVX512::factory
#else
#define ASANET_AVX512_BUILD(factory) nullptr
#endif

//! The builds of the kernel table made by `factory` (a function of every capability namespace).
#define ASANET_KERNEL_BUILDS(factory)                                        \
  ::asanet::cpu::KernelBuilds<decltype(::asanet::cpu::DEFAULT::factory())> { \
    &::asanet::cpu::DEFAULT::factory, ASANET_AVX2_BUILD(factory)             \
  }
//! Likewise for a kernel table also built for AVX-512.
#define ASANET_KERNEL_BUILDS_WITH_AVX512(factory)                                              \
  ::asanet::cpu::KernelBuilds<decltype(::asanet::cpu::DEFAULT::factory())> {                   \
    &::asanet::cpu::DEFAULT::factory, ASANET_AVX2_BUILD(factory), ASANET_AVX512_BUILD(factory) \
  }
