// SPDX-License-Identifier: MIT
// facecap_pcl: greedy labeling with whole-span consistency.
#include "facecap_pcl/labeling.h"

#include <omp.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <limits>
#include <map>
#include <optional>
#include <set>
#include <stdexcept>
#include <unordered_map>

#include "detail/frame_batch.h"
#include "detail/frame_memo.h"
#include "detail/kdtree.h"
#include "detail/stages.h"
#include "facecap_pcl/local_coords.h"
#include "facecap_pcl/point_cloud.h"

namespace facecap_pcl {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

struct Fragment {
    std::size_t column = 0;
    std::vector<std::size_t> frames;
    bool assigned = false;
    // The best candidate seen, for the rejection report.
    std::string reason = "no marker estimate within the threshold at any probe frame";
    int nearest = -1;
    double nearest_mean = kNaN;
};

struct Evaluation {
    bool ok = false;
    double mean = kNaN;
    std::string reason;
};

struct Proposal {
    double mean;
    std::size_t fragment;
    int marker;  // mesh index
};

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

// Undoes swaps: at a frame where markers i and k both sit far from their
// neighbor estimates but each sits near the other's, exchange them.
//
// A swap needs two flagged markers in its frame (farther than thr from the
// estimate that leaves them out). With stride > 1, the frames checked first
// are every stride-th one and the frames where a marker's trajectory breaks
// (an end of a captured run, or a step of more than thr from the last frame
// or to the next); around each checked frame with a flagged marker the
// check then spreads to every frame within stride - 1, and on from those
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
std::vector<SwapFix> fix_swaps(Take& take, const MarkerMesh& mesh, const std::vector<int>& cols,
                               const LocalPredictor& pred, double thr, int min_neighbors, int stride, int threads,
                               std::size_t* checked) {
    const std::size_t mm = cols.size(), nf = take.num_frames();
    const std::size_t s = static_cast<std::size_t>(stride);
    // need[f]: frame f is to be checked; done[f]: it was.
    std::vector<std::uint8_t> need(nf, s == 1 ? 1 : 0), done(nf, 0);
    if (s > 1) {
        const double step2 = thr * thr;
#pragma omp parallel for schedule(static) num_threads(threads)
        for (std::size_t f = 0; f < nf; ++f) {
            bool at = f % s == 0 || f + 1 == nf;
            for (std::size_t i = 0; i < mm && !at; ++i) {
                const std::size_t c = static_cast<std::size_t>(cols[i]);
                if (!take.present(f, c)) continue;
                for (const std::size_t g : {f - 1, f + 1}) {
                    if (g >= nf || !take.present(g, c) ||
                        (take.at(f, c) - take.at(g, c)).squaredNorm() > step2) {
                        at = true;
                        break;
                    }
                }
            }
            need[f] = at;
        }
    }
    // Frames are independent (a swap is undone within its frame): in
    // parallel, the swapped pairs gathered per frame and merged in order.
    std::vector<std::vector<std::pair<int, int>>> per_frame(nf);
    // The verdict on frame f, from its positions (mesh order, swapped in
    // place with the take) and the estimates that leave each marker out;
    // true where a marker is flagged.
    auto undo_swaps_at = [&](std::size_t f, double* pos, const double* est, const int* count,
                             const std::uint8_t* want) {
        std::vector<int> flagged;
        for (std::size_t i = 0; i < mm; ++i) {
            if (!want[i] || count[i] < min_neighbors) continue;
            if ((Eigen::Map<const Eigen::Vector3d>(&pos[3 * i]) - Eigen::Map<const Eigen::Vector3d>(&est[3 * i])).norm() > thr)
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
                    per_frame[f].emplace_back(std::min(i, k), std::max(i, k));
                }
            }
        return !flagged.empty();
    };
    std::vector<std::uint8_t> any_flagged(nf, 0);
    std::vector<std::size_t> todo;
    *checked = 0;
    for (;;) {
        todo.clear();
        for (std::size_t f = 0; f < nf; ++f)
            if (need[f] && !done[f]) todo.push_back(f);
        if (todo.empty()) break;
        *checked += todo.size();
        // Four frames at a time: predict(i) for every present marker of
        // each (the neighborhoods' sums gathered once, downdated per marker:
        // equal to about 1e-9), the frames side by side in SIMD lanes.
        const std::size_t groups = (todo.size() + 3) / 4;
#pragma omp parallel for schedule(static) num_threads(threads)
        for (std::size_t g = 0; g < groups; ++g) {
            thread_local detail::FrameBatch batch_tls;
            detail::FrameBatch& batch = batch_tls;  // (one lookup of the thread's storage)
            const std::size_t q0 = 4 * g, n = std::min<std::size_t>(4, todo.size() - q0);
            batch.resize(mm);
            for (std::size_t l = 0; l < n; ++l) {
                double* const pos = batch.positions(l);
                gather_frame(take, cols, todo[q0 + l], pos);
                for (std::size_t i = 0; i < mm; ++i) batch.want(l)[i] = finite3(&pos[3 * i]);
            }
            batch.predict(pred, n, false);
            for (std::size_t l = 0; l < n; ++l) {
                const std::size_t f = todo[q0 + l];
                done[f] = 1;
                any_flagged[f] = undo_swaps_at(f, batch.positions(l), batch.estimates(l), batch.counts(l), batch.want(l));
            }
        }
        if (s == 1) break;
        for (const std::size_t f : todo)
            if (any_flagged[f])
                for (std::size_t g = f >= s - 1 ? f - (s - 1) : 0; g < std::min(nf, f + s); ++g) need[g] = 1;
    }
    std::map<std::pair<int, int>, std::vector<std::size_t>> swapped;
    for (std::size_t f = 0; f < nf; ++f)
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

// How the rounds treat what the rounds before them found.
enum class Rounds {
    kIncremental,     // each round searches again only where the joins since changed the take
    kRedoEverything,  // each round searches and judges everything again (detail::label_redoing_rounds)
};

// label, with the scan of the coordinates where `check`.
LabelResult label_impl(const Take& take, const MarkerMesh* mesh_in, const LabelOptions& o,
                       const ProgressFn& progress, bool check, Rounds rounds = Rounds::kIncremental) {
    if (!(o.threshold_ratio > 0.0)) throw std::invalid_argument("threshold_ratio must be positive");
    if (o.min_neighbors < 1) throw std::invalid_argument("min_neighbors must be at least 1");
    if (o.swap_check_stride < 1) throw std::invalid_argument("swap_check_stride must be at least 1");
    if (check) check_coordinates(take, "label");
    // The fragments are read from `take`; `out` gets back the ones nobody took.
    LabelResult result{take.without_unlabeled(), {}};
    Take& out = result.take;
    LabelReport& rep = result.report;
    std::optional<MarkerMesh> own;
    if (!mesh_in) own = MarkerMesh::from_take(take);
    const MarkerMesh& mesh = mesh_in ? *mesh_in : *own;
    const std::vector<int> cols = mesh_to_take_columns(mesh, take);
    const std::size_t mm = cols.size(), nf = take.num_frames(), nm = take.num_markers();
    const LocalPredictor pred(mesh, parse_frame_method(o.frame_method), parse_weighting(o.weighting));
    const double thr = o.threshold_ratio * mesh.mean_edge_length();
    const double accept = o.accept_ratio * mesh.mean_edge_length();
    rep.threshold = thr;
    const int threads = o.threads > 0 ? o.threads : omp_get_max_threads();
    if (o.fix_swaps)
        rep.swaps = fix_swaps(out, mesh, cols, pred, thr, o.min_neighbors, o.swap_check_stride, threads,
                              &rep.swap_check_frames);

    std::vector<Fragment> frags;
    for (std::size_t u = 0; u < take.num_unlabeled(); ++u) {
        Fragment fr;
        fr.column = u;
        const Take::Span sp = take.unlabeled_span(u);
        for (std::size_t f = sp.first; f < sp.end(); ++f)
            if (finite3(sp.xyz + 3 * (f - sp.first))) fr.frames.push_back(f);
        if (!fr.frames.empty()) frags.push_back(std::move(fr));
    }
    const std::size_t stride =
            std::max<std::size_t>(1, static_cast<std::size_t>(std::lround(o.probe_interval_s * take.rate())));
    const long horizon = std::lround(o.continuity_s * take.rate());
    // The present samples of each mesh marker in `out` as runs of frames
    // [first, last], kept up to date as fragments are joined.
    using Run = std::pair<std::size_t, std::size_t>;
    std::vector<std::vector<Run>> runs(mm);
#pragma omp parallel for schedule(static) num_threads(threads)
    for (std::size_t i = 0; i < mm; ++i)
        for (std::size_t f = 0; f < nf; ++f)
            if (out.present(f, cols[i])) {
                if (!runs[i].empty() && runs[i].back().second + 1 == f) runs[i].back().second = f;
                else runs[i].emplace_back(f, f);
            }
    auto add_runs = [&](std::size_t i, const std::vector<std::size_t>& frames) {
        std::vector<Run>& r = runs[i];
        for (std::size_t g : frames) {
            auto it = std::lower_bound(r.begin(), r.end(), Run{g, g});
            if (it != r.begin() && std::prev(it)->second + 1 >= g) {
                it = std::prev(it);
                it->second = std::max(it->second, g);
            } else {
                it = r.insert(it, Run{g, g});
            }
            const auto next = std::next(it);
            if (next != r.end() && next->first <= it->second + 1) {
                it->second = std::max(it->second, next->second);
                r.erase(next);
            }
        }
    };
    // predict(i, ...) reads only i's neighbors and theirs: a frame in mesh
    // order needs only those (and i) gathered, into #M x 3 entries.
    std::vector<std::vector<int>> ring2(mm);
    for (std::size_t i = 0; i < mm; ++i) {
        std::vector<int>& r = ring2[i];
        r.push_back(static_cast<int>(i));
        for (int j : mesh.neighbors(i)) {
            r.push_back(j);
            for (int k : mesh.neighbors(static_cast<std::size_t>(j))) r.push_back(k);
        }
        std::sort(r.begin(), r.end());
        r.erase(std::unique(r.begin(), r.end()), r.end());
    }
    auto gather_ring = [&](int i, std::size_t f, std::vector<double>& q) {
        q.resize(3 * mm);
        for (int k : ring2[static_cast<std::size_t>(i)]) {
            const auto x = out.at(f, static_cast<std::size_t>(cols[static_cast<std::size_t>(k)]));
            for (int c = 0; c < 3; ++c) q[3 * static_cast<std::size_t>(k) + static_cast<std::size_t>(c)] = x(c);
        }
    };
    // deformation_at's answers, per thread: the probes across a gap of a
    // marker, and its whole-span checks, all ask for the deformation at the
    // gap's two ends. An answer holds until a fragment is joined at its frame.
    detail::FrameMemo<Eigen::Vector3d> deformations(nf, mm, threads);
    // d = p - p^ of marker i at frame f (a labeled sample), or false.
    auto deformation_at = [&](int i, std::size_t f, Eigen::Vector3d* d) {
        return deformations.get(omp_get_thread_num(), f, static_cast<std::size_t>(i), d, [&](Eigen::Vector3d* out) {
            thread_local std::vector<double> q_tls;
            std::vector<double>& q = q_tls;  // (one lookup of the thread's storage)
            gather_ring(i, f, q);
            Eigen::Vector3d p;
            if (pred.predict(i, q.data(), &p) < o.min_neighbors) return false;
            *out = Eigen::Map<const Eigen::Vector3d>(&q[3 * i]) - p;
            return true;
        });
    };
    // The expected offset of marker i over [first, last] from its labeled
    // samples just before and after (the gap-filling blend, §4.3).
    struct Offset {
        Eigen::Vector3d d0 = Eigen::Vector3d::Zero(), d1 = Eigen::Vector3d::Zero();
        long f0 = -1, f1 = -1;
        Eigen::Vector3d at(std::size_t g) const {
            if (f0 >= 0 && f1 >= 0) {
                const double t = static_cast<double>(static_cast<long>(g) - f0) / static_cast<double>(f1 - f0);
                return (1.0 - t) * d0 + t * d1;
            }
            if (f0 >= 0) return d0;
            if (f1 >= 0) return d1;
            return Eigen::Vector3d::Zero();
        }
    };
    auto offset_for = [&](int i, std::size_t first, std::size_t last) {
        Offset off;
        if (horizon <= 0) return off;
        const std::vector<Run>& r = runs[static_cast<std::size_t>(i)];
        // The last present frame before `first`, and the first after `last`.
        auto it = std::lower_bound(r.begin(), r.end(), first, [](const Run& a, std::size_t f) { return a.first < f; });
        if (it != r.begin()) {
            const std::size_t f = std::min(std::prev(it)->second, first - 1);
            if (static_cast<long>(first) - static_cast<long>(f) <= horizon && deformation_at(i, f, &off.d0))
                off.f0 = static_cast<long>(f);
        }
        auto jt = std::upper_bound(r.begin(), r.end(), last, [](std::size_t f, const Run& a) { return f < a.second; });
        if (jt != r.end()) {
            const std::size_t f = std::max(jt->first, last + 1);
            if (static_cast<long>(f) - static_cast<long>(last) <= horizon && deformation_at(i, f, &off.d1))
                off.f1 = static_cast<long>(f);
        }
        return off;
    };
    // Whole-span check of fragment u as marker i (mesh index).
    auto evaluate = [&](const Fragment& fr, int i) {
        Evaluation ev;
        for (std::size_t g : fr.frames)
            if (out.present(g, cols[i])) {
                ev.reason = "overlaps the trajectory of its nearest marker in time";
                return ev;
            }
        // Two hypotheses: the plain estimate p^ (the paper), and p^ plus the
        // deformation carried across the gap. d depends on which neighbors
        // gave p^, so the carried one can be worse: the better one is judged.
        const Offset off = offset_for(i, fr.frames.front(), fr.frames.back());
        const bool has_off = off.f0 >= 0 || off.f1 >= 0;
        std::size_t n_eval = 0, n_out[2] = {0, 0};
        double sum[2] = {0.0, 0.0};
        // Four frames at a time (their fits side by side), taken in order.
        std::array<std::vector<double>, 4> pos;
        const int targets[4] = {i, i, i, i};
        for (std::size_t q0 = 0; q0 < fr.frames.size(); q0 += 4) {
            const std::size_t n = std::min<std::size_t>(4, fr.frames.size() - q0);
            const double* at[4];
            Eigen::Vector3d p[4];
            int count[4];
            for (std::size_t k = 0; k < n; ++k) gather_ring(i, fr.frames[q0 + k], pos[k]), at[k] = pos[k].data();
            pred.predict_many(n, targets, at, p, count);
            for (std::size_t k = 0; k < n; ++k) {
                if (count[k] < o.min_neighbors) continue;
                const std::size_t g = fr.frames[q0 + k];
                const Eigen::Vector3d x = take.unlabeled_at(g, fr.column);
                const double d0 = (x - p[k]).norm();
                const double d1 = has_off ? (x - p[k] - off.at(g)).norm() : d0;
                ++n_eval;
                n_out[0] += d0 > thr;
                n_out[1] += d1 > thr;
                sum[0] += d0;
                sum[1] += d1;
            }
        }
        const int h = sum[1] < sum[0] ? 1 : 0;
        ev.mean = n_eval ? sum[h] / static_cast<double>(n_eval) : kNaN;
        const double need = std::max(std::min<double>(o.min_evidence_frames, fr.frames.size()),
                                     o.min_evidence * fr.frames.size());
        if (n_eval == 0 || static_cast<double>(n_eval) < need) {
            ev.reason = "too few frames where its nearest marker could be estimated";
            return ev;
        }
        if (static_cast<double>(n_out[h]) > o.max_outlier_fraction * n_eval || !(ev.mean <= accept)) {
            ev.reason = "drifts away from its nearest marker's estimate over its span";
            return ev;
        }
        ev.ok = true;
        return ev;
    };
    auto note = [&](Fragment& fr, int i, const Evaluation& ev) {
        if (fr.nearest < 0 || (std::isfinite(ev.mean) && !(ev.mean >= fr.nearest_mean))) {
            fr.nearest = i;
            fr.nearest_mean = ev.mean;
            fr.reason = ev.ok ? "another fragment fits its marker better" : ev.reason;
        }
    };
    // The rounds, done incrementally. A probe at frame f reads `out` only
    // within `horizon` frames of f, and a whole-span check only within
    // `horizon` frames of its fragment's span: what a round found there holds
    // until a round joins a fragment whose span meets that window. Each round
    // searches again only the probes, and judges again only the pairs, whose
    // window changed; the rest would find and judge the same (a pair judged
    // fit that was not joined either lost its fragment or now overlaps), so
    // the outcome is that of searching and judging everything every round.
    const std::size_t reach = static_cast<std::size_t>(std::max(horizon, 0L));
    // Probe frames: each fragment's every `stride`-th frame and its last.
    struct Probe {
        std::size_t frame = 0;
        std::vector<std::size_t> present;  // fragments present at the frame, by column
        int owners = 0;                    // unassigned fragments whose frame it is
        std::vector<std::pair<std::size_t, int>> found;
    };
    std::vector<Probe> probes;
    std::vector<std::vector<std::size_t>> probes_of(frags.size());
    // The fragments in order of their first frame, and the longest span.
    std::vector<std::size_t> by_first(frags.size());
    std::size_t longest = 0;
    for (std::size_t k = 0; k < frags.size(); ++k) {
        by_first[k] = k;
        longest = std::max(longest, frags[k].frames.back() - frags[k].frames.front());
    }
    std::stable_sort(by_first.begin(), by_first.end(), [&](std::size_t a, std::size_t b) {
        return frags[a].frames.front() < frags[b].frames.front();
    });
    {
        std::vector<std::pair<std::size_t, std::size_t>> at;  // (frame, fragment)
        for (std::size_t k = 0; k < frags.size(); ++k) {
            const auto& fr = frags[k].frames;
            for (std::size_t q = 0; q < fr.size(); q += stride) at.emplace_back(fr[q], k);
            if ((fr.size() - 1) % stride != 0) at.emplace_back(fr.back(), k);
        }
        std::sort(at.begin(), at.end());
        for (const auto& [f, k] : at) {
            if (probes.empty() || probes.back().frame != f) probes.emplace_back().frame = f;
            ++probes.back().owners;
            probes_of[k].push_back(probes.size() - 1);
        }
        // The fragments present at each probe frame: a sweep in time order.
        std::vector<std::size_t> active;
        std::size_t next = 0;
        for (Probe& pr : probes) {
            while (next < by_first.size() && frags[by_first[next]].frames.front() <= pr.frame)
                active.push_back(by_first[next++]);
            active.erase(std::remove_if(active.begin(), active.end(),
                                        [&](std::size_t k) { return frags[k].frames.back() < pr.frame; }),
                         active.end());
            for (std::size_t k : active)
                if (take.unlabeled_present(pr.frame, frags[k].column)) pr.present.push_back(k);
            std::sort(pr.present.begin(), pr.present.end(),
                      [&](std::size_t a, std::size_t b) { return frags[a].column < frags[b].column; });
        }
    }
    // Kept as the rounds go, so that what a round must search again, the
    // pairs it lists and the fragments it changed cost in proportion to what
    // it joined (and a byte per probe), not a pass over every probe's and
    // fragment's records: a long take needs a round per few seconds of it,
    // which made those passes quadratic in its length.
    //  - dirty: the probes whose window changed since their last search
    //    (all, at first);
    //  - holds: the probes that some unassigned fragment owns and whose last
    //    search found a pair (the others list none);
    //  - by_first and longest (above), for the fragments near a joined span.
    std::vector<std::size_t> dirty(probes.size());
    std::vector<std::uint8_t> is_dirty(probes.size(), 1), holds(probes.size(), 0);
    for (std::size_t q = 0; q < probes.size(); ++q) dirty[q] = q;
    // Per (fragment, marker): the round it was last met while listing a
    // round's pairs, and its last judgement (round, evaluation).
    std::vector<int> met(frags.size() * mm, -1);
    std::vector<int> changed_near(frags.size(), -1);  // the last round that changed a fragment's window
    std::unordered_map<std::size_t, std::pair<int, Evaluation>> judged;
    auto pair_key = [&](const std::pair<std::size_t, int>& p) {
        return p.first * mm + static_cast<std::size_t>(p.second);
    };
    for (int round = 0; round < o.max_rounds; ++round) {
        ++rep.rounds;
        if (rounds == Rounds::kRedoEverything) {
            // Every window counts as changed since the last round.
            dirty.clear();
            for (std::size_t q = 0; q < probes.size(); ++q) is_dirty[q] = 1, dirty.push_back(q);
            std::fill(changed_near.begin(), changed_near.end(), round);
        }
        // Probe frames still owned by an unassigned fragment and not searched
        // since their window changed: searched again, in parallel. (A probe
        // no fragment owns any more is never searched again.)
        std::vector<std::size_t> to_search;
        for (std::size_t q : dirty) {
            is_dirty[q] = 0;
            if (probes[q].owners > 0) to_search.push_back(q);
        }
        dirty.clear();
        std::sort(to_search.begin(), to_search.end());
        ProgressTicker ticker(progress, "label (round " + std::to_string(round + 1) + ")", to_search.size());
        std::vector<std::vector<std::pair<std::size_t, int>>> found_at(to_search.size());
        std::atomic<std::size_t> probes_done{0};
#pragma omp parallel num_threads(threads)
        {
            detail::KdTree tree;
            // The tree keeps its own copy of the points: one cloud per thread serves every probe.
            const pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
            std::vector<std::size_t> ids;
            std::vector<int> hits;
            std::vector<float> sqd;
            std::vector<double> frame_pos;
            std::vector<int> missing, counts;
            std::vector<Eigen::Vector3d> estimates;
            std::vector<const double*> frame_of;
#pragma omp for schedule(dynamic, 16)
            for (std::size_t s = 0; s < to_search.size(); ++s) {
                if (omp_get_thread_num() == 0) ticker.tick(probes_done.load());
                ++probes_done;
                const Probe& pr = probes[to_search[s]];
                const std::size_t f = pr.frame;
                cloud->clear();
                ids.clear();
                for (std::size_t k : pr.present) {
                    if (frags[k].assigned) continue;
                    const Eigen::Vector3d v = take.unlabeled_at(f, frags[k].column);
                    cloud->push_back(pcl::PointXYZ(static_cast<float>(v.x()), static_cast<float>(v.y()),
                                                   static_cast<float>(v.z())));
                    ids.push_back(k);
                }
                if (ids.empty()) continue;
                gather_frame(out, cols, f, frame_pos);
                // The estimates of the frame's missing markers, their fits side by side.
                missing.clear();
                for (std::size_t i = 0; i < mm; ++i) {
                    const int mi = static_cast<int>(i);
                    if (finite3(&frame_pos[3 * i])) continue;
                    if (pred.present_neighbors(mi, frame_pos.data()) < o.min_neighbors) continue;
                    missing.push_back(mi);
                }
                estimates.resize(missing.size());
                counts.resize(missing.size());
                frame_of.assign(missing.size(), frame_pos.data());
                pred.predict_many(missing.size(), missing.data(), frame_of.data(), estimates.data(), counts.data());
                bool built = false;
                for (std::size_t q = 0; q < missing.size(); ++q) {
                    const int mi = missing[q];
                    if (counts[q] < o.min_neighbors) continue;
                    if (!built) {  // the tree, only for a frame with an estimate to search around
                        tree.set_points(cloud);
                        built = true;
                    }
                    const Eigen::Vector3d& p = estimates[q];
                    const Offset off = offset_for(mi, f, f);
                    for (const Eigen::Vector3d& e : {Eigen::Vector3d(p), Eigen::Vector3d(p + off.at(f))}) {
                        const pcl::PointXYZ pt(static_cast<float>(e.x()), static_cast<float>(e.y()),
                                               static_cast<float>(e.z()));
                        if (tree.radius_search(pt, thr, hits, sqd) > 0)
                            for (int h : hits) found_at[s].emplace_back(ids[static_cast<std::size_t>(h)], mi);
                        if (off.f0 < 0 && off.f1 < 0) break;
                    }
                }
            }
        }
        for (std::size_t s = 0; s < to_search.size(); ++s) {
            Probe& pr = probes[to_search[s]];
            pr.found = std::move(found_at[s]);
            holds[to_search[s]] = !pr.found.empty();
        }
        // The pairs found now, each once, in probe order (as a full search
        // would list them); judged again where their fragment's window
        // changed since their last judgement, in parallel; then noted and
        // proposed in that order.
        std::vector<std::pair<std::size_t, int>> pairs;
        for (std::size_t q = 0; q < probes.size(); ++q) {
            if (!holds[q]) continue;
            const Probe& pr = probes[q];
            for (const auto& pair : pr.found) {
                const std::size_t key = pair_key(pair);
                if (frags[pair.first].assigned || met[key] == round) continue;
                met[key] = round;
                const auto it = judged.find(key);
                if (it == judged.end() || it->second.first <= changed_near[pair.first]) pairs.push_back(pair);
            }
        }
        std::vector<Evaluation> evals(pairs.size());
#pragma omp parallel for schedule(dynamic) num_threads(threads)
        for (std::size_t k = 0; k < pairs.size(); ++k) evals[k] = evaluate(frags[pairs[k].first], pairs[k].second);
        std::vector<Proposal> proposals;
        for (std::size_t k = 0; k < pairs.size(); ++k) {
            judged[pair_key(pairs[k])] = {round, evals[k]};
            note(frags[pairs[k].first], pairs[k].second, evals[k]);
            if (evals[k].ok) proposals.push_back({evals[k].mean, pairs[k].first, pairs[k].second});
        }
        // The best total fit wins a contested fragment or marker.
        std::sort(proposals.begin(), proposals.end(), [](const Proposal& a, const Proposal& b) {
            return a.mean < b.mean || (a.mean == b.mean && a.fragment < b.fragment);
        });
        std::vector<Run> joined;  // the spans joined this round
        for (const Proposal& pr : proposals) {
            Fragment& fr = frags[pr.fragment];
            if (fr.assigned) continue;
            const std::size_t m = static_cast<std::size_t>(cols[pr.marker]);
            bool overlap = false;
            for (std::size_t g : fr.frames) overlap |= out.present(g, m);
            if (overlap) continue;
            for (std::size_t g : fr.frames) {
                out.at(g, m) = take.unlabeled_at(g, fr.column);
                out.flags()[g * nm + m] = kLabeled;
                deformations.changed(g);  // the frame's deformations are made again
            }
            add_runs(static_cast<std::size_t>(pr.marker), fr.frames);
            fr.assigned = true;
            for (std::size_t q : probes_of[pr.fragment])
                if (--probes[q].owners == 0) holds[q] = 0;
            joined.emplace_back(fr.frames.front(), fr.frames.back());
            rep.labeled_samples += fr.frames.size();
            rep.assignments.push_back({take.unlabeled_names()[fr.column], take.names()[m], fr.frames.front(),
                                       fr.frames.back(), fr.frames.size(), pr.mean});
        }
        if (joined.empty()) break;
        // Mark the windows the joined spans reach: the probes within `reach`
        // frames of a span, the fragments whose span comes within `reach`.
        for (const Run& j : joined) {
            const std::size_t lo = j.first > reach ? j.first - reach : 0, hi = j.second + reach;
            auto it = std::lower_bound(probes.begin(), probes.end(), lo,
                                       [](const Probe& p, std::size_t f) { return p.frame < f; });
            for (; it != probes.end() && it->frame <= hi; ++it) {
                const std::size_t q = static_cast<std::size_t>(it - probes.begin());
                if (!is_dirty[q]) is_dirty[q] = 1, dirty.push_back(q);
            }
        }
        // A fragment whose window meets a joined span starts at most
        // reach + longest frames before the span and ends at most reach after.
        for (const Run& j : joined) {
            const std::size_t from = j.first > reach + longest ? j.first - reach - longest : 0;
            auto it = std::lower_bound(by_first.begin(), by_first.end(), from,
                                       [&](std::size_t k, std::size_t f) { return frags[k].frames.front() < f; });
            for (; it != by_first.end() && frags[*it].frames.front() <= j.second + reach; ++it) {
                const std::size_t k = *it;
                if (frags[k].assigned || changed_near[k] == round) continue;
                const std::size_t lo = frags[k].frames.front() > reach ? frags[k].frames.front() - reach : 0;
                const std::size_t hi = frags[k].frames.back() + reach;
                if (j.first <= hi && j.second >= lo) changed_near[k] = round;
            }
        }
    }
    // Keep only the fragments nobody took.
    for (const Fragment& fr : frags)
        if (!fr.assigned) {
            const Take::Span sp = take.unlabeled_span(fr.column);
            out.add_unlabeled(take.unlabeled_names()[fr.column], sp.first,
                              std::vector<double>(sp.xyz, sp.xyz + 3 * sp.length));
            LabelRejection rj;
            rj.fragment = take.unlabeled_names()[fr.column];
            rj.first = fr.frames.front();
            rj.last = fr.frames.back();
            rj.samples = fr.frames.size();
            rj.reason = fr.reason;
            rj.nearest_marker = fr.nearest >= 0 ? mesh.names()[fr.nearest] : "";
            rj.nearest_mean_distance = fr.nearest_mean;
            rep.rejections.push_back(rj);
        }
    return result;
}

}  // namespace

LabelResult label(const Take& take, const MarkerMesh* mesh, const LabelOptions& options,
                  const ProgressFn& progress) {
    return label_impl(take, mesh, options, progress, true);
}

LabelResult detail::label_unchecked(const Take& take, const MarkerMesh* mesh, const LabelOptions& options,
                                    const ProgressFn& progress) {
    return label_impl(take, mesh, options, progress, false);
}

LabelResult detail::label_redoing_rounds(const Take& take, const MarkerMesh* mesh, const LabelOptions& options) {
    return label_impl(take, mesh, options, {}, true, Rounds::kRedoEverything);
}

}  // namespace facecap_pcl
