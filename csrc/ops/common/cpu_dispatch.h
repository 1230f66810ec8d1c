// Run-time choice between the generic and the AVX2 builds of the kernels in csrc/ops/cpu/vectorized/.
//
// CMakeLists.txt compiles every vectorized/*.cpp twice: with CPU_CAPABILITY=DEFAULT, and on x86-64
// with CPU_CAPABILITY=AVX2 and -mavx2 -mfma. Each copy lives in its own namespace
// (asanet::cpu::DEFAULT / asanet::cpu::AVX2). Include this header only from translation units
// built without AVX2 flags.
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

}  // namespace asanet::cpu
