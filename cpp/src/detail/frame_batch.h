// SPDX-License-Identifier: MIT
// facecap_pcl (private): buffers for LocalPredictor::predict_all on several
// frames at once.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "facecap_pcl/local_coords.h"

namespace facecap_pcl {
namespace detail {

/// Up to four frames of m markers side by side: frame k's positions and
/// estimates (m x 3, mesh order), its neighbor counts and the markers
/// wanted (m each), for predict_all on all of them at once.
class FrameBatch {
public:
    void resize(std::size_t markers) {
        m_ = markers;
        pos_.resize(4 * 3 * m_);
        est_.resize(4 * 3 * m_);
        count_.resize(4 * m_);
        est_in_.resize(4 * 3 * m_);
        count_in_.resize(4 * m_);
        want_.resize(4 * m_);
    }
    double* positions(std::size_t k) { return pos_.data() + 3 * m_ * k; }
    std::uint8_t* want(std::size_t k) { return want_.data() + m_ * k; }
    const double* estimates(std::size_t k) const { return est_.data() + 3 * m_ * k; }
    const int* counts(std::size_t k) const { return count_.data() + m_ * k; }
    /// After predict_both: the estimates with the target in the frames.
    const double* estimates_in_frames(std::size_t k) const { return est_in_.data() + 3 * m_ * k; }
    const int* counts_in_frames(std::size_t k) const { return count_in_.data() + m_ * k; }

    /// predict_all of frames [0, n) (n <= 4) of the batch.
    void predict(const LocalPredictor& pred, std::size_t n, bool target_in_frames) {
        const Lanes l = lanes(n);
        pred.predict_all(n, l.p, l.e, l.c, l.w, target_in_frames);
    }
    /// predict_all of frames [0, n) both ways (LocalPredictor::predict_all_both):
    /// leaving the target out (estimates, counts) and with it in the frames
    /// (estimates_in_frames, counts_in_frames).
    void predict_both(const LocalPredictor& pred, std::size_t n) {
        const Lanes l = lanes(n);
        pred.predict_all_both(n, l.p, l.e, l.c, l.ei, l.ci, l.w);
    }

private:
    // Frame k's arrays, k < n: positions, estimates and counts (leaving the
    // target out, and with it in the frames), markers wanted.
    struct Lanes {
        const double* p[4];
        double *e[4], *ei[4];
        int *c[4], *ci[4];
        const std::uint8_t* w[4];
    };
    Lanes lanes(std::size_t n) {
        Lanes l;
        for (std::size_t k = 0; k < n; ++k) {
            l.p[k] = positions(k), l.w[k] = want(k);
            l.e[k] = est_.data() + 3 * m_ * k, l.c[k] = count_.data() + m_ * k;
            l.ei[k] = est_in_.data() + 3 * m_ * k, l.ci[k] = count_in_.data() + m_ * k;
        }
        return l;
    }

    std::size_t m_ = 0;
    std::vector<double> pos_, est_, est_in_;
    std::vector<int> count_, count_in_;
    std::vector<std::uint8_t> want_;
};

}  // namespace detail
}  // namespace facecap_pcl
