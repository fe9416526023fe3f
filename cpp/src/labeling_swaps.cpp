// SPDX-License-Identifier: MIT
// facecap_pcl: the labeler's swap check (detail::fix_swaps), which undoes label swaps between labeled markers.
#include "detail/labeling_swaps.h"

#include <algorithm>
#include <cstdint>
#include <map>
#include <set>
#include <utility>

#include "detail/frame_batch.h"
#include "detail/frame_gather.h"

namespace facecap_pcl {
namespace {

// The mesh-index pairs (lower first) whose swap was undone at each frame.
using PairsByFrame = std::vector<std::vector<std::pair<int, int>>>;

// Exchanges take columns ci and ck over frames first..last.
void exchange_columns(Take& take, int ci, int ck, std::size_t first, std::size_t last) {
    for (std::size_t f = first; f <= last; ++f) {
        const Eigen::Vector3d tmp = take.at(f, ci);
        take.at(f, ci) = take.at(f, ck);
        take.at(f, ck) = tmp;
    }
}

// Whether exchanging columns ci and ck over first..last (already done in
// `take`) joins their trajectories to the frames around the run better than
// the labels as captured did. A label swap breaks both trajectories where it
// starts and ends, by about the distance between the markers; undoing it
// mends those breaks. Where the trajectories run on unbroken into the run,
// the neighbours' verdict was wrong (on a body, where the mesh joins limbs
// that cross, such as two knees in a gait cycle), and undoing it would make
// the breaks. Each marker captured beside the run counts, so that one that
// appears at the run's start (after a gap) does not hide the other's
// unbroken trajectory. With neither captured on either side, there is
// nothing to contradict the verdict.
bool undo_joins_trajectories(const Take& take, int ci, int ck, std::size_t first, std::size_t last) {
    double undone = 0.0, captured = 0.0;
    // Each marker's own join, where it is captured beside the run: its
    // sample at `in` as undone (column c) and as captured (the other column).
    auto join = [&](std::size_t in, std::size_t out) {
        if (!take.present(in, ci) || !take.present(in, ck)) return;
        for (const auto& [c, other] : {std::pair<int, int>{ci, ck}, std::pair<int, int>{ck, ci}}) {
            if (!take.present(out, c)) continue;
            undone += (take.at(in, c) - take.at(out, c)).norm();
            captured += (take.at(in, other) - take.at(out, c)).norm();
        }
    };
    if (first > 0) join(first, first - 1);
    if (last + 1 < take.num_frames()) join(last, last + 1);
    return undone <= captured;
}

// The frames the screened check (stride s > 1) looks at first: every s-th
// frame, the last, and those where a trajectory breaks (an end of a
// captured run, or a step of more than thr from the last frame or to the
// next). With s == 1, every frame.
std::vector<std::uint8_t> frames_to_check_first(const Take& take, const std::vector<int>& cols, double thr,
                                                std::size_t s, int threads) {
    const std::size_t mm = cols.size(), nf = take.num_frames();
    std::vector<std::uint8_t> need(nf, s == 1 ? 1 : 0);
    if (s > 1) {
        const double step2 = thr * thr;
#pragma omp parallel for schedule(static) num_threads(threads)
        for (std::size_t f = 0; f < nf; ++f) {
            bool at = f % s == 0 || f + 1 == nf;
            for (std::size_t i = 0; i < mm && !at; ++i) {
                const std::size_t c = static_cast<std::size_t>(cols[i]);
                if (!take.present(f, c)) continue;
                for (const std::size_t g : {f - 1, f + 1}) {
                    if (g >= nf || !take.present(g, c) || (take.at(f, c) - take.at(g, c)).squaredNorm() > step2) {
                        at = true;
                        break;
                    }
                }
            }
            need[f] = at;
        }
    }
    return need;
}

// The verdict on one frame of the swap check: a marker is flagged where it
// sits farther than thr from the estimate that leaves it out, and two
// flagged markers are exchanged where each sits within thr of the other's
// estimate and the exchange fits better.
struct SwapVerdict {
    Take& take;
    const std::vector<int>& cols;  // the take column of each mesh marker
    const LocalPredictor& pred;
    double thr;
    int min_neighbors;

    // The verdict on frame f, from its positions (mesh order, swapped in
    // place with the take) and the estimates that leave each marker out;
    // true where a marker is flagged. The pairs exchanged go to *pairs.
    bool undo_swaps_at(std::size_t f, double* pos, const double* est, const int* count, const std::uint8_t* want,
                       std::vector<std::pair<int, int>>* pairs) const {
        const std::size_t mm = cols.size();
        std::vector<int> flagged;
        for (std::size_t i = 0; i < mm; ++i) {
            if (!want[i] || count[i] < min_neighbors) continue;
            if ((Eigen::Map<const Eigen::Vector3d>(&pos[3 * i]) - Eigen::Map<const Eigen::Vector3d>(&est[3 * i]))
                        .norm() > thr)
                flagged.push_back(static_cast<int>(i));
        }
        std::set<int> swapped;
        for (std::size_t a = 0; a < flagged.size(); ++a)
            for (std::size_t b = a + 1; b < flagged.size(); ++b) {
                const int i = flagged[a], k = flagged[b];
                if (swapped.count(i) || swapped.count(k)) continue;
                Eigen::Vector3d pi, pk;
                if (pred.predict(i, pos, &pi, k) < min_neighbors || pred.predict(k, pos, &pk, i) < min_neighbors)
                    continue;
                const Eigen::Map<const Eigen::Vector3d> xi(&pos[3 * i]), xk(&pos[3 * k]);
                const double kept = (xi - pi).norm() + (xk - pk).norm();
                const double swap_i = (xk - pi).norm(), swap_k = (xi - pk).norm();
                if (swap_i < thr && swap_k < thr && swap_i + swap_k < kept) {
                    exchange_columns(take, cols[i], cols[k], f, f);
                    for (int c = 0; c < 3; ++c) std::swap(pos[3 * i + c], pos[3 * k + c]);
                    swapped.insert(i);
                    swapped.insert(k);
                    pairs->emplace_back(std::min(i, k), std::max(i, k));
                }
            }
        return !flagged.empty();
    }
};

// Checks the frames of `todo` (SwapVerdict), marks them done, and notes
// which had a flagged marker. Frames are independent (a swap is undone
// within its frame): in parallel, the swapped pairs gathered per frame.
// Four frames at a time: predict(i) for every present marker of each (the
// neighborhoods' sums gathered once, downdated per marker: equal to about
// 1e-9), the frames side by side in SIMD lanes.
void check_frames(const SwapVerdict& verdict, const std::vector<std::size_t>& todo, int threads,
                  std::vector<std::uint8_t>& done, std::vector<std::uint8_t>& any_flagged, PairsByFrame& per_frame) {
    const std::size_t mm = verdict.cols.size();
    const std::size_t groups = (todo.size() + 3) / 4;
#pragma omp parallel for schedule(static) num_threads(threads)
    for (std::size_t g = 0; g < groups; ++g) {
        thread_local detail::FrameBatch batch_tls;
        detail::FrameBatch& batch = batch_tls;  // (one lookup of the thread's storage)
        const std::size_t q0 = 4 * g, n = std::min<std::size_t>(4, todo.size() - q0);
        batch.resize(mm);
        for (std::size_t l = 0; l < n; ++l) {
            double* const pos = batch.positions(l);
            detail::gather_frame(verdict.take, verdict.cols, todo[q0 + l], pos);
            for (std::size_t i = 0; i < mm; ++i) batch.want(l)[i] = detail::finite3(&pos[3 * i]);
        }
        batch.predict(verdict.pred, n, false);
        for (std::size_t l = 0; l < n; ++l) {
            const std::size_t f = todo[q0 + l];
            done[f] = 1;
            any_flagged[f] = verdict.undo_swaps_at(f, batch.positions(l), batch.estimates(l), batch.counts(l),
                                                   batch.want(l), &per_frame[f]);
        }
    }
}

// Around each frame of `todo` with a flagged marker, every frame within
// s - 1 is to be checked too.
void spread_checks(const std::vector<std::size_t>& todo, const std::vector<std::uint8_t>& any_flagged, std::size_t s,
                   std::vector<std::uint8_t>& need) {
    const std::size_t nf = need.size();
    for (const std::size_t f : todo)
        if (any_flagged[f])
            for (std::size_t g = f >= s - 1 ? f - (s - 1) : 0; g < std::min(nf, f + s); ++g) need[g] = 1;
}

// The frames each pair was exchanged at, as runs of consecutive frames (by
// pair, then frame): a run stays undone where that mends the trajectories
// around it (undo_joins_trajectories), and is put back as captured where it
// does not.
std::vector<SwapFix> swap_runs(Take& take, const MarkerMesh& mesh, const std::vector<int>& cols,
                               const PairsByFrame& per_frame) {
    std::map<std::pair<int, int>, std::vector<std::size_t>> swapped;
    for (std::size_t f = 0; f < per_frame.size(); ++f)
        for (const auto& pair : per_frame[f]) swapped[pair].push_back(f);
    std::vector<SwapFix> runs;
    for (const auto& [pair, frames] : swapped) {
        std::size_t s = 0;
        while (s < frames.size()) {
            std::size_t e = s;
            while (e + 1 < frames.size() && frames[e + 1] == frames[e] + 1) ++e;
            const int ci = cols[static_cast<std::size_t>(pair.first)], ck = cols[static_cast<std::size_t>(pair.second)];
            if (undo_joins_trajectories(take, ci, ck, frames[s], frames[e]))
                runs.push_back({mesh.names()[pair.first], mesh.names()[pair.second], frames[s], frames[e]});
            else
                exchange_columns(take, ci, ck, frames[s], frames[e]);
            s = e + 1;
        }
    }
    return runs;
}

}  // namespace

// A swap needs two flagged markers in its frame (farther than thr from the
// estimate that leaves them out). With stride > 1, the frames checked first
// are every stride-th one and the frames where a marker's trajectory breaks
// (frames_to_check_first); around each checked frame with a flagged marker
// the check then spreads to every frame within stride - 1, and on from those
// that have one too. Every run of frames with flagged markers that holds one
// of the first frames is so found whole, and each frame checked gets the
// verdict it gets with stride 1. A swap starts and ends with such a break
// unless the two markers are within thr of each other there, where they are
// seldom flagged; one shorter than stride frames that starts and ends so
// close could be missed. Noise seldom breaks a trajectory at this step
// (0.2% of the frames of the 56-marker benchmark take, against 53% at
// thr / 2). Spreading from frames with two flagged markers only would check
// half as many frames, but it missed single frames inside swaps that the
// check of every frame undoes (swaps planted on the shortest mesh edges).
std::vector<SwapFix> detail::fix_swaps(Take& take, const MarkerMesh& mesh, const std::vector<int>& cols,
                                       const LocalPredictor& pred, double thr, int min_neighbors, int stride,
                                       int threads, std::size_t* checked) {
    const std::size_t nf = take.num_frames();
    const std::size_t s = static_cast<std::size_t>(stride);
    // need[f]: frame f is to be checked; done[f]: it was.
    std::vector<std::uint8_t> need = frames_to_check_first(take, cols, thr, s, threads), done(nf, 0);
    PairsByFrame per_frame(nf);
    const SwapVerdict verdict{take, cols, pred, thr, min_neighbors};
    std::vector<std::uint8_t> any_flagged(nf, 0);
    std::vector<std::size_t> todo;
    *checked = 0;
    for (;;) {
        todo.clear();
        for (std::size_t f = 0; f < nf; ++f)
            if (need[f] && !done[f]) todo.push_back(f);
        if (todo.empty()) break;
        *checked += todo.size();
        check_frames(verdict, todo, threads, done, any_flagged, per_frame);
        if (s == 1) break;
        spread_checks(todo, any_flagged, s, need);
    }
    return swap_runs(take, mesh, cols, per_frame);
}

}  // namespace facecap_pcl
