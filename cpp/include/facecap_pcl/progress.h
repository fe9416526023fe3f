// SPDX-License-Identifier: MIT
// facecap_pcl: progress reporting for long takes.
#pragma once

#include <functional>
#include <string>

namespace facecap_pcl {

/// Called now and then by a stage with its name and the fraction done
/// (0..1). Empty: no reporting. It must not throw.
using ProgressFn = std::function<void(const std::string& stage, double fraction)>;

/// Calls `fn` about every 1% of `total` steps (and at the end).
class ProgressTicker {
public:
    ProgressTicker(const ProgressFn& fn, std::string stage, std::size_t total)
        : fn_(fn), stage_(std::move(stage)), total_(total), step_(total / 100 + 1) {}
    /// `done` steps are behind: reports when a new percent is reached (or
    /// at the last step). Calls may skip steps (one thread of many ticking).
    void tick(std::size_t done) {
        if (fn_ && (done >= next_ || done + 1 == total_)) {
            fn_(stage_, total_ ? static_cast<double>(done + 1) / static_cast<double>(total_) : 1.0);
            next_ = done + step_;
        }
    }

private:
    const ProgressFn& fn_;
    std::string stage_;
    std::size_t total_, step_, next_ = 0;
};

}  // namespace facecap_pcl
