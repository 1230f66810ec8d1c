// Parallel loops whose work is handed out in chunks, in order, to whichever thread asks next,
// for the kernels in csrc/ops/cpu/vectorized/.
//
// at::parallel_for splits a range into one contiguous share per thread, fixed in advance, so a
// thread slowed by other work on its core (a virtual CPU shared with the host's other guests)
// holds up the end of the loop. Here each thread takes the next chunk of the range when it has
// finished its last one, so a slowed thread takes fewer chunks and no thread waits for a share.
//
// Which thread runs a chunk may change from run to run, never what a chunk computes: kernels
// that use this write every output value from a function of the input and of its own chunk
// only, so results stay bitwise the same for any thread count and scheduling.
#pragma once

#ifndef CPU_CAPABILITY
#error "chunk_queue.h is built per CPU capability: include it only from csrc/ops/cpu/vectorized/"
#endif

#include <ATen/Parallel.h>

#include <algorithm>
#include <atomic>
#include <cstdint>

namespace asanet::cpu {
namespace CPU_CAPABILITY {

//! The chunks [k * chunk, min((k + 1) * chunk, count)) of [0, count), handed out in order of k.
class ChunkQueue {
 public:
  ChunkQueue(int64_t count, int64_t chunk) : count_(count), chunk_(std::max<int64_t>(chunk, 1)) {}

  int64_t chunks() const { return (count_ + chunk_ - 1) / chunk_; }

  //! Writes the next chunk not yet taken into [begin, end); false when none is left.
  bool next(int64_t& begin, int64_t& end) {
    const int64_t index = next_.fetch_add(1, std::memory_order_relaxed);
    if (index >= chunks()) return false;
    begin = index * chunk_;
    end = std::min(count_, begin + chunk_);
    return true;
  }
  //! The same for chunks of one item: writes the next item not yet taken into `item`.
  bool next(int64_t& item) {
    int64_t end = 0;
    return next(item, end);
  }

 private:
  int64_t count_, chunk_;
  std::atomic<int64_t> next_{0};
};

//! Chunks per thread that balanced_chunk aims for: with one or two chunks each, a thread that
//! takes one chunk more than the others holds up the end of the loop by a large share of it.
constexpr int64_t kChunksPerThread = 4;

//! Items per chunk for a loop over [0, count): `chunk` (the size that pays for a chunk's set-up),
//! made smaller, down to `smallest`, where [0, count) would otherwise give each of
//! at::get_num_threads() threads fewer than kChunksPerThread chunks (small images).
inline int64_t balanced_chunk(int64_t count, int64_t chunk, int64_t smallest) {
  const int64_t shares = kChunksPerThread * std::max<int64_t>(at::get_num_threads(), 1);
  const int64_t even_share = (count + shares - 1) / shares;
  return std::max(smallest, std::min(chunk, even_share));
}

//! Runs thread_body(chunks) once on each of at most at::get_num_threads() threads (no more
//! than there are chunks of `chunk` items in [0, count)): each body sets up its per-thread
//! scratch, then takes chunks with chunks.next() until none is left, and ends with whatever the
//! end of a task needs (stream_fence()). Nested in a parallel region, or with one thread, one
//! body runs on the calling thread and takes every chunk.
template <typename ThreadBody>
void parallel_for_chunks(int64_t count, int64_t chunk, ThreadBody&& thread_body) {
  if (count <= 0) return;
  ChunkQueue chunks(count, chunk);
  const int64_t threads = std::min<int64_t>(at::get_num_threads(), chunks.chunks());
  // One body per call of the function, whatever share of [0, threads) that call is given.
  at::parallel_for(0, threads, 1, [&](int64_t, int64_t) { thread_body(chunks); });
}

}  // namespace CPU_CAPABILITY
}  // namespace asanet::cpu
