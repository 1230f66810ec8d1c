// Scratch memory that starts on a cache line (64 bytes), for the kernels' row buffers.
// std::vector's memory comes from malloc, aligned to 16 bytes only, so a 64-byte AVX-512 load or
// store at a vector boundary of such a row would span two cache lines; in an AlignedBuffer every
// row starts on a line (row_stride), and each such access touches one line (timings:
// docs/performance.md, kernel memory layout).
//
// Built per CPU capability with the kernels that use it (csrc/ops/cpu/vectorized/), in their
// namespace: an inline function of a unit built with vector flags must not be the copy the
// linker keeps for the generic build.
#pragma once

#ifndef CPU_CAPABILITY
#error "aligned_buffer.h is built per CPU capability: include it only from csrc/ops/cpu/vectorized/"
#endif

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <new>
#include <type_traits>

namespace asanet::cpu {
namespace CPU_CAPABILITY {

//! Bytes of a cache line: the alignment of every AlignedBuffer.
constexpr std::size_t kCacheLineBytes = 64;

//! How an AlignedBuffer starts: zeros (as std::vector's values), or unset, for a buffer whose
//! owner writes every value before it reads it (a megabyte of zeros costs a pass over memory).
enum class InitialValues { kZeros, kUnset };

//! `count` values of T, zero-initialised unless `initial` says otherwise, starting on a cache
//! line.
template <typename T>
class AlignedBuffer {
  static_assert(std::is_trivially_copyable_v<T>, "AlignedBuffer holds plain values");

 public:
  explicit AlignedBuffer(std::size_t count, InitialValues initial = InitialValues::kZeros) : size_(count) {
    const std::size_t bytes = (count * sizeof(T) + kCacheLineBytes - 1) / kCacheLineBytes * kCacheLineBytes;
    void* memory = std::aligned_alloc(kCacheLineBytes, bytes > 0 ? bytes : kCacheLineBytes);
    if (memory == nullptr) throw std::bad_alloc();
    if (initial == InitialValues::kZeros) std::memset(memory, 0, bytes);
    storage_.reset(static_cast<T*>(memory));
  }
  T* data() { return storage_.get(); }
  const T* data() const { return storage_.get(); }
  std::size_t size() const { return size_; }
  T* begin() { return data(); }
  T* end() { return data() + size_; }
  T& operator[](std::size_t index) { return data()[index]; }
  const T& operator[](std::size_t index) const { return data()[index]; }

 private:
  struct Free {
    void operator()(T* pointer) const { std::free(pointer); }
  };
  std::size_t size_;
  std::unique_ptr<T, Free> storage_;
};

//! Values of T from one row's start to the next in a buffer of rows `width` long: `width`
//! rounded up to whole cache lines, so every row of an AlignedBuffer starts on one.
template <typename T>
constexpr int64_t aligned_row_pitch(int64_t width) {
  constexpr int64_t per_line = static_cast<int64_t>(kCacheLineBytes / sizeof(T));
  return (width + per_line - 1) / per_line * per_line;
}

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu
