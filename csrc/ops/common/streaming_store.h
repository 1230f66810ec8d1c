// Streaming (non-temporal) stores for the large outputs of the kernels in csrc/ops/cpu/vectorized/.
//
// A plain store to memory that is not in the cache first reads the line it writes (the CPU must
// own it), so writing a tensor costs about twice its size in memory traffic. A streaming store
// writes whole lines around the cache, without that read (the fill rates of both:
// docs/performance.md, kernel memory layout). Outputs of tens of MB are read by the next op long
// after they would have left the cache, so streaming them loses nothing; small outputs (a few
// hundred kB at the demo size) are read from the cache by the next op, and streaming them would
// send that read to memory, so kernels stream only outputs of kStreamingBytes and more.
//
// Streaming stores are weakly ordered: each task ends with stream_fence() before another thread
// may read what it wrote. Aligned vectors only (the full vector at a multiple of its size);
// anything else, and builds without AVX2, store plainly (store_output).
#pragma once

#ifndef CPU_CAPABILITY
#error "streaming_store.h is built per CPU capability: include it only from csrc/ops/cpu/vectorized/"
#endif

#include <ATen/cpu/vec/vec.h>

#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <type_traits>

#if defined(CPU_CAPABILITY_AVX2) || defined(CPU_CAPABILITY_AVX512)
#include <immintrin.h>
#endif

namespace asanet::cpu {
namespace CPU_CAPABILITY {

//! Outputs (all of one op call's written tensors together) from this size on are streamed: above
//! a core's L2 cache (1.25-2 MB on the x86-64 server CPUs of today), so the next op reads them
//! from memory anyway and is not slowed by finding them outside the cache.
constexpr int64_t kStreamingBytes = int64_t{4} << 20;

//! True where this build has streaming vector stores for scalar_t (float, double, and the int32
//! / int64 of auto_select's index maps).
template <typename scalar_t>
constexpr bool has_streaming_stores() {
#if defined(CPU_CAPABILITY_AVX2) || defined(CPU_CAPABILITY_AVX512)
  return std::is_same_v<scalar_t, float> || std::is_same_v<scalar_t, double> ||
         std::is_same_v<scalar_t, int32_t> || std::is_same_v<scalar_t, int64_t>;
#else
  return false;
#endif
}

//! Whether an op writing `bytes` of output of scalar_t streams it: where this build can, from
//! kStreamingBytes on, unless the environment variable ASANET_STREAMING_STORES is "0" (read at
//! every call, so that a benchmark or a test can compare both ways in one process).
template <typename scalar_t>
inline bool streams_output(int64_t bytes) {
  const char* setting = std::getenv("ASANET_STREAMING_STORES");
  const bool disabled = setting != nullptr && std::strcmp(setting, "0") == 0;
  return has_streaming_stores<scalar_t>() && bytes >= kStreamingBytes && !disabled;
}

//! Orders this thread's streaming stores before its later stores (end of a parallel task).
inline void stream_fence() {
#if defined(CPU_CAPABILITY_AVX2) || defined(CPU_CAPABILITY_AVX512)
  _mm_sfence();
#endif
}

//! A full vector streamed to `pointer`, which must be aligned to the vector's size.
template <typename scalar_t>
inline void stream_vector(scalar_t* pointer, const at::vec::Vectorized<scalar_t>& value) {
#if defined(CPU_CAPABILITY_AVX512)
  if constexpr (std::is_same_v<scalar_t, float>) {
    _mm512_stream_ps(pointer, value);
  } else if constexpr (std::is_same_v<scalar_t, double>) {
    _mm512_stream_pd(pointer, value);
  } else {
    _mm512_stream_si512(reinterpret_cast<__m512i*>(pointer), value);
  }
#elif defined(CPU_CAPABILITY_AVX2)
  if constexpr (std::is_same_v<scalar_t, float>) {
    _mm256_stream_ps(pointer, value);
  } else if constexpr (std::is_same_v<scalar_t, double>) {
    _mm256_stream_pd(pointer, value);
  } else {
    _mm256_stream_si256(reinterpret_cast<__m256i*>(pointer), value);
  }
#else
  value.store(pointer);
#endif
}

//! Stores a value or a vector of values at `pointer`: a vector streamed where `streaming` and
//! `pointer` is aligned to it, anything else with a plain store.
template <typename scalar_t, typename T>
inline void store_output(scalar_t* pointer, const T& value, bool streaming) {
  if constexpr (std::is_same_v<T, at::vec::Vectorized<scalar_t>>) {
    if (streaming && reinterpret_cast<std::uintptr_t>(pointer) % sizeof(T) == 0) {
      stream_vector(pointer, value);
    } else {
      value.store(pointer);
    }
  } else {
    *pointer = value;
  }
}

//! The first `count` values of a vector (a row's tail): plainly, unless it is a whole vector.
template <typename scalar_t>
inline void store_output(scalar_t* pointer, const at::vec::Vectorized<scalar_t>& value, int64_t count,
                         bool streaming) {
  if (count == at::vec::Vectorized<scalar_t>::size()) {
    store_output(pointer, value, streaming);
  } else {
    value.store(pointer, count);
  }
}

//! Copies `count` values from `from` into the output row `to` (store_output, vector by vector).
template <typename scalar_t>
inline void copy_row(const scalar_t* from, int64_t count, scalar_t* to, bool streaming) {
  using Vec = at::vec::Vectorized<scalar_t>;
  for (int64_t j = 0; j < count; j += Vec::size()) {
    const int64_t n = std::min<int64_t>(Vec::size(), count - j);
    store_output(to + j, Vec::loadu(from + j, n), n, streaming);
  }
}

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu
