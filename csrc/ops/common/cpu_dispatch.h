// Run-time choice between the generic, AVX2 and AVX-512 builds of the kernels in
// csrc/ops/cpu/vectorized/.
//
// CMakeLists.txt compiles every vectorized/*.cpp twice: with CPU_CAPABILITY=DEFAULT, and on x86-64
// with CPU_CAPABILITY=AVX2 and -mavx2 -mfma (some also a third time, with CPU_CAPABILITY=AVX512).
// Each copy lives in its own namespace (asanet::cpu::DEFAULT / AVX2 / AVX512). Include this
// header only from translation units built without AVX2 flags.
#pragma once

#include <ATen/Context.h>

#include <string>

namespace asanet::cpu {

//! True when the AVX2 copies were built, the CPU has AVX2 and FMA, and ATen's own capability
//! allows them (so ATEN_CPU_CAPABILITY=default also selects the generic copies, handy to compare).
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

}  // namespace asanet::cpu
