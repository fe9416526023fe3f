// SPDX-License-Identifier: MIT
// facecap_pcl (private): answers computed from one frame of a take that is
// being changed, kept until that frame changes.
#pragma once

#include <cstddef>
#include <cstdint>
#include <unordered_map>
#include <vector>

namespace facecap_pcl {
namespace detail {

/// Per thread, answers by (frame, key), each kept with the version of its
/// frame it was made from. get() from several threads at once is safe;
/// changed() must not run beside it (the labeling calls it between its
/// parallel passes). A thread's answers are dropped when it holds more than
/// `capacity`: they are made again, the same.
template <class T>
class FrameMemo {
public:
    FrameMemo(std::size_t frames, std::size_t keys_per_frame, int threads, std::size_t capacity = std::size_t{1} << 20)
        : keys_(keys_per_frame),
          capacity_(capacity),
          version_(frames, 0),
          known_(static_cast<std::size_t>(threads > 0 ? threads : 1)) {}

    /// The answer for (frame, key): the one made since the frame last
    /// changed, or made now by make(T*) -> bool (false: none, which is kept too).
    template <class Make>
    bool get(int thread, std::size_t frame, std::size_t key, T* out, Make&& make) {
        auto& known = known_[static_cast<std::size_t>(thread)];
        if (known.size() > capacity_) known.clear();
        Entry& e = known[frame * keys_ + key];
        if (!e.made || e.version != version_[frame]) {
            e.ok = make(&e.value);
            e.made = true;
            e.version = version_[frame];
        }
        if (e.ok) *out = e.value;
        return e.ok;
    }

    /// Frame `frame` changed: its answers are made again when asked for.
    void changed(std::size_t frame) { ++version_[frame]; }

private:
    struct Entry {
        std::uint32_t version = 0;
        bool made = false, ok = false;
        T value{};
    };
    std::size_t keys_, capacity_;
    std::vector<std::uint32_t> version_;
    std::vector<std::unordered_map<std::size_t, Entry>> known_;
};

}  // namespace detail
}  // namespace facecap_pcl
