// SPDX-License-Identifier: MIT
// facecap_pcl (private): LocalPredictor's batched predictions, and buffers for up to four frames of them.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "facecap_pcl/local_coords.h"

namespace facecap_pcl {
namespace detail {

/// LocalPredictor's batched predictions, for the stages: each gives what the
/// one-at-a-time predictions it stands for give, bit for bit, faster.
struct PredictorBatches {
    /// pred.predict(targets[k], positions[k], &out[k], exclude) for the n
    /// estimates k < n (counts[k]: what it returns; out[k] is left as it was
    /// where that is 0). With "fit" frames the fits of all n run four at a
    /// time, which pays for several estimates (markers of one frame, or one
    /// marker at several frames).
    static void predict_many(const LocalPredictor& pred, std::size_t n, const int* targets,
                             const double* const* positions, Eigen::Vector3d* out, int* counts, int exclude = -1) {
        pred.predict_many(n, targets, positions, out, counts, exclude);
    }

    /// pred.predict_all(positions[k], out[k], counts[k], want[k],
    /// target_in_frames) for the n frames k < n (n <= 4; want[k] may be
    /// null). With "fit" frames the n frames run side by side in SIMD lanes
    /// (with the target in the frames, for uniform weights only); otherwise
    /// one after the other.
    /// \throws std::invalid_argument when n > 4.
    static void predict_all(const LocalPredictor& pred, std::size_t n, const double* const* positions,
                            double* const* out, int* const* counts, const std::uint8_t* const* want,
                            bool target_in_frames) {
        pred.predict_all(n, positions, out, counts, want, target_in_frames);
    }

    /// predict_all(pred, n, positions, out, counts, want, false) and
    /// predict_all(pred, n, positions, out_in, counts_in, want, true) at
    /// once: with "fit" frames and uniform weights, each neighborhood's sums
    /// are gathered once for both (n >= 2).
    /// \throws std::invalid_argument when n > 4.
    static void predict_all_both(const LocalPredictor& pred, std::size_t n, const double* const* positions,
                                 double* const* out, int* const* counts, double* const* out_in, int* const* counts_in,
                                 const std::uint8_t* const* want) {
        pred.predict_all_both(n, positions, out, counts, out_in, counts_in, want);
    }
};

/// Up to four frames of m markers side by side: frame k's positions and
/// estimates (m x 3, mesh order), its neighbor counts and the markers
/// wanted (m each), for PredictorBatches::predict_all on all of them at once.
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

    /// PredictorBatches::predict_all of frames [0, n) (n <= 4) of the batch.
    void predict(const LocalPredictor& pred, std::size_t n, bool target_in_frames) {
        const Lanes l = lanes(n);
        PredictorBatches::predict_all(pred, n, l.p, l.e, l.c, l.w, target_in_frames);
    }
    /// PredictorBatches::predict_all_both of frames [0, n):
    /// leaving the target out (estimates, counts) and with it in the frames
    /// (estimates_in_frames, counts_in_frames).
    void predict_both(const LocalPredictor& pred, std::size_t n) {
        const Lanes l = lanes(n);
        PredictorBatches::predict_all_both(pred, n, l.p, l.e, l.c, l.ei, l.ci, l.w);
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
