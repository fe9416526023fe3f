// SPDX-License-Identifier: MIT
// facecap_pcl (private): see memory.h.
#include "detail/memory.h"

#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <cstdint>

namespace facecap_pcl {
namespace detail {

void prefault(void* p, std::size_t bytes) {
#ifdef MADV_POPULATE_WRITE
    constexpr std::size_t kMin = std::size_t{8} << 20, kChunk = std::size_t{16} << 20;
    if (bytes < kMin) return;
    const std::uintptr_t page = static_cast<std::uintptr_t>(sysconf(_SC_PAGESIZE));
    // The whole pages inside the block (its ends may share a page with others).
    const std::uintptr_t first = (reinterpret_cast<std::uintptr_t>(p) + page - 1) / page * page;
    const std::uintptr_t end = (reinterpret_cast<std::uintptr_t>(p) + bytes) / page * page;
    if (end <= first) return;
    const std::size_t chunks = (end - first + kChunk - 1) / kChunk;
    // Chunks of whole pages on every thread; a refusal (an old kernel)
    // leaves the pages to be faulted in where they are written.
#ifdef _OPENMP
#pragma omp parallel for schedule(dynamic)
#endif
    for (std::size_t c = 0; c < chunks; ++c) {
        const std::uintptr_t a = first + c * kChunk, b = std::min<std::uintptr_t>(end, a + kChunk);
        (void)madvise(reinterpret_cast<void*>(a), b - a, MADV_POPULATE_WRITE);
    }
#else
    (void)p;
    (void)bytes;
#endif
}

}  // namespace detail
}  // namespace facecap_pcl
