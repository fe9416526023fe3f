// SPDX-License-Identifier: MIT
// facecap_pcl (private): large arrays filled without a page fault per page
// on one thread.
#pragma once

#include <cstddef>
#include <vector>

namespace facecap_pcl {
namespace detail {

/// Asks the kernel to back [p, p + bytes) (memory this process allocated
/// and has not touched) with pages, from several threads at once: a fresh
/// page costs a fault where it is first written, which on a virtual machine
/// can cost more than the write, and a serial fill or copy would take those
/// faults one after the other. Below a few MB, or where the kernel lacks
/// MADV_POPULATE_WRITE (Linux 5.14), it does nothing: the pages are then
/// faulted in where they are written, as without it.
void prefault(void* p, std::size_t bytes);

/// Room in v for n elements; where it takes a new allocation, its fresh
/// pages are faulted in by prefault (v's elements are then gone).
template <class T>
void reserve_prefaulted(std::vector<T>& v, std::size_t n) {
    if (n <= v.capacity()) return;
    std::vector<T>().swap(v);
    v.reserve(n);
    prefault(v.data(), n * sizeof(T));
}

/// v.assign(n, value), in room made by reserve_prefaulted.
template <class T>
void assign_prefaulted(std::vector<T>& v, std::size_t n, const T& value) {
    reserve_prefaulted(v, n);
    v.assign(n, value);
}

/// v = src, the same way.
template <class T>
void copy_prefaulted(std::vector<T>& v, const std::vector<T>& src) {
    reserve_prefaulted(v, src.size());
    v.assign(src.begin(), src.end());
}

}  // namespace detail
}  // namespace facecap_pcl
