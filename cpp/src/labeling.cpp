// SPDX-License-Identifier: MIT
// facecap_pcl: greedy labeling with whole-span consistency.
#include "facecap_pcl/labeling.h"

#include <omp.h>
#include <pcl/kdtree/kdtree_flann.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <map>
#include <optional>
#include <set>
#include <stdexcept>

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

// Undoes swaps: at a frame where markers i and k both sit far from their
// neighbor estimates but each sits near the other's, exchange them.
std::vector<SwapFix> fix_swaps(Take& take, const MarkerMesh& mesh, const std::vector<int>& cols,
                               const LocalPredictor& pred, double thr, int min_neighbors, int threads) {
    const std::size_t mm = cols.size(), nf = take.num_frames();
    // Frames are independent (a swap is undone within its frame): in
    // parallel, the swapped pairs gathered per frame and merged in order.
    std::vector<std::vector<std::pair<int, int>>> per_frame(nf);
#pragma omp parallel for schedule(static) num_threads(threads)
    for (std::size_t f = 0; f < nf; ++f) {
        std::vector<double> pos;
        std::vector<int> flagged;
        gather_frame(take, cols, f, pos);
        Eigen::Vector3d p;
        for (std::size_t i = 0; i < mm; ++i) {
            if (!finite3(&pos[3 * i])) continue;
            if (pred.predict(static_cast<int>(i), pos.data(), &p) < min_neighbors) continue;
            if ((Eigen::Map<const Eigen::Vector3d>(&pos[3 * i]) - p).norm() > thr)
                flagged.push_back(static_cast<int>(i));
        }
        std::set<int> done;
        for (std::size_t a = 0; a < flagged.size(); ++a)
            for (std::size_t b = a + 1; b < flagged.size(); ++b) {
                const int i = flagged[a], k = flagged[b];
                if (done.count(i) || done.count(k)) continue;
                Eigen::Vector3d pi, pk;
                if (pred.predict(i, pos.data(), &pi, k) < min_neighbors ||
                    pred.predict(k, pos.data(), &pk, i) < min_neighbors)
                    continue;
                const Eigen::Map<const Eigen::Vector3d> xi(&pos[3 * i]), xk(&pos[3 * k]);
                const double kept = (xi - pi).norm() + (xk - pk).norm();
                const double swap_i = (xk - pi).norm(), swap_k = (xi - pk).norm();
                if (swap_i < thr && swap_k < thr && swap_i + swap_k < kept) {
                    const Eigen::Vector3d tmp = take.at(f, cols[i]);
                    take.at(f, cols[i]) = take.at(f, cols[k]);
                    take.at(f, cols[k]) = tmp;
                    for (int c = 0; c < 3; ++c) std::swap(pos[3 * i + c], pos[3 * k + c]);
                    done.insert(i);
                    done.insert(k);
                    per_frame[f].emplace_back(std::min(i, k), std::max(i, k));
                }
            }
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
            runs.push_back({mesh.names()[pair.first], mesh.names()[pair.second], frames[s], frames[e]});
            s = e + 1;
        }
    }
    return runs;
}

}  // namespace

LabelResult label(const Take& take, const MarkerMesh* mesh_in, const LabelOptions& o,
                  const ProgressFn& progress) {
    if (!(o.threshold_ratio > 0.0)) throw std::invalid_argument("threshold_ratio must be positive");
    if (o.min_neighbors < 1) throw std::invalid_argument("min_neighbors must be at least 1");
    check_coordinates(take, "label");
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
    if (o.fix_swaps) rep.swaps = fix_swaps(out, mesh, cols, pred, thr, o.min_neighbors, threads);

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
    // Present frames of each mesh marker in `out`, refreshed every round.
    std::vector<std::vector<std::size_t>> present(mm);
    auto refresh_present = [&]() {
        for (std::size_t i = 0; i < mm; ++i) {
            present[i].clear();
            for (std::size_t f = 0; f < nf; ++f)
                if (out.present(f, cols[i])) present[i].push_back(f);
        }
    };
    // d = p - p^ of marker i at frame f (a labeled sample), or false.
    auto deformation_at = [&](int i, std::size_t f, Eigen::Vector3d* d) {
        std::vector<double> q;
        gather_frame(out, cols, f, q);
        Eigen::Vector3d p;
        if (pred.predict(i, q.data(), &p) < o.min_neighbors) return false;
        *d = Eigen::Map<const Eigen::Vector3d>(&q[3 * i]) - p;
        return true;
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
        const auto& pf = present[i];
        auto it = std::lower_bound(pf.begin(), pf.end(), first);
        if (it != pf.begin()) {
            const std::size_t f = *std::prev(it);
            if (static_cast<long>(first) - static_cast<long>(f) <= horizon && deformation_at(i, f, &off.d0))
                off.f0 = static_cast<long>(f);
        }
        auto jt = std::upper_bound(pf.begin(), pf.end(), last);
        if (jt != pf.end()) {
            const std::size_t f = *jt;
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
        Eigen::Vector3d p;
        std::vector<double> pos;
        for (std::size_t g : fr.frames) {
            gather_frame(out, cols, g, pos);
            if (pred.predict(i, pos.data(), &p) < o.min_neighbors) continue;
            const Eigen::Vector3d x = take.unlabeled_at(g, fr.column);
            const double d0 = (x - p).norm();
            const double d1 = has_off ? (x - p - off.at(g)).norm() : d0;
            ++n_eval;
            n_out[0] += d0 > thr;
            n_out[1] += d1 > thr;
            sum[0] += d0;
            sum[1] += d1;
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
    for (int round = 0; round < o.max_rounds; ++round) {
        ++rep.rounds;
        refresh_present();
        // Probe frames: each unassigned fragment every `stride` frames and at its end.
        std::set<std::size_t> probes;
        for (const Fragment& fr : frags) {
            if (fr.assigned) continue;
            for (std::size_t k = 0; k < fr.frames.size(); k += stride) probes.insert(fr.frames[k]);
            probes.insert(fr.frames.back());
        }
        ProgressTicker ticker(progress, "label (round " + std::to_string(round + 1) + ")", probes.size());
        // The unassigned fragments present at each probe frame, by column (a
        // sweep over the probes in time order).
        const std::vector<std::size_t> probe_frames(probes.begin(), probes.end());
        std::vector<std::vector<std::size_t>> at_probe(probe_frames.size());
        {
            std::vector<std::size_t> order;
            for (std::size_t k = 0; k < frags.size(); ++k)
                if (!frags[k].assigned) order.push_back(k);
            std::sort(order.begin(), order.end(),
                      [&](std::size_t a, std::size_t b) { return frags[a].frames.front() < frags[b].frames.front(); });
            std::vector<std::size_t> active;
            std::size_t next = 0;
            for (std::size_t q = 0; q < probe_frames.size(); ++q) {
                const std::size_t f = probe_frames[q];
                while (next < order.size() && frags[order[next]].frames.front() <= f) active.push_back(order[next++]);
                active.erase(std::remove_if(active.begin(), active.end(),
                                            [&](std::size_t k) { return frags[k].frames.back() < f; }),
                             active.end());
                for (std::size_t k : active)
                    if (take.unlabeled_present(f, frags[k].column)) at_probe[q].push_back(k);
                std::sort(at_probe[q].begin(), at_probe[q].end(),
                          [&](std::size_t a, std::size_t b) { return frags[a].column < frags[b].column; });
            }
        }
        // Per probe frame, in parallel: the (fragment, marker) pairs whose
        // marker estimate has the fragment within the threshold, in the order
        // the search finds them.
        std::vector<std::vector<std::pair<std::size_t, int>>> found_at(probe_frames.size());
        std::atomic<std::size_t> probes_done{0};
#pragma omp parallel num_threads(threads)
        {
            pcl::KdTreeFLANN<pcl::PointXYZ> tree;
            std::vector<int> hits;
            std::vector<float> sqd;
            std::vector<double> frame_pos;
#pragma omp for schedule(dynamic, 16)
            for (std::size_t q = 0; q < probe_frames.size(); ++q) {
                if (omp_get_thread_num() == 0) ticker.tick(probes_done.load());
                ++probes_done;
                if (at_probe[q].empty()) continue;
                const std::size_t f = probe_frames[q];
                pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
                for (std::size_t k : at_probe[q]) {
                    const Eigen::Vector3d v = take.unlabeled_at(f, frags[k].column);
                    cloud->push_back(pcl::PointXYZ(static_cast<float>(v.x()), static_cast<float>(v.y()),
                                                   static_cast<float>(v.z())));
                }
                tree.setInputCloud(cloud);
                gather_frame(out, cols, f, frame_pos);
                for (std::size_t i = 0; i < mm; ++i) {
                    const int mi = static_cast<int>(i);
                    if (finite3(&frame_pos[3 * i])) continue;
                    if (pred.present_neighbors(mi, frame_pos.data()) < o.min_neighbors) continue;
                    Eigen::Vector3d p;
                    if (pred.predict(mi, frame_pos.data(), &p) < o.min_neighbors) continue;
                    const Offset off = offset_for(mi, f, f);
                    for (const Eigen::Vector3d& e : {Eigen::Vector3d(p), Eigen::Vector3d(p + off.at(f))}) {
                        const pcl::PointXYZ pt(static_cast<float>(e.x()), static_cast<float>(e.y()),
                                               static_cast<float>(e.z()));
                        if (tree.radiusSearch(pt, thr, hits, sqd) > 0)
                            for (int h : hits) found_at[q].emplace_back(at_probe[q][static_cast<std::size_t>(h)], mi);
                        if (off.f0 < 0 && off.f1 < 0) break;
                    }
                }
            }
        }
        // Each pair once, in probe order; judged over the fragment's whole
        // span in parallel, then noted and proposed in that order.
        std::set<std::pair<std::size_t, int>> tried;
        std::vector<std::pair<std::size_t, int>> pairs;
        for (const auto& found : found_at)
            for (const auto& pair : found)
                if (tried.insert(pair).second) pairs.push_back(pair);
        std::vector<Evaluation> evals(pairs.size());
#pragma omp parallel for schedule(dynamic) num_threads(threads)
        for (std::size_t k = 0; k < pairs.size(); ++k) evals[k] = evaluate(frags[pairs[k].first], pairs[k].second);
        std::vector<Proposal> proposals;
        for (std::size_t k = 0; k < pairs.size(); ++k) {
            note(frags[pairs[k].first], pairs[k].second, evals[k]);
            if (evals[k].ok) proposals.push_back({evals[k].mean, pairs[k].first, pairs[k].second});
        }
        // The best total fit wins a contested fragment or marker.
        std::sort(proposals.begin(), proposals.end(), [](const Proposal& a, const Proposal& b) {
            return a.mean < b.mean || (a.mean == b.mean && a.fragment < b.fragment);
        });
        std::size_t applied = 0;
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
            }
            fr.assigned = true;
            ++applied;
            rep.labeled_samples += fr.frames.size();
            rep.assignments.push_back({take.unlabeled_names()[fr.column], take.names()[m], fr.frames.front(),
                                       fr.frames.back(), fr.frames.size(), pr.mean});
        }
        if (applied == 0) break;
    }
    // Keep only the fragments nobody took.
    std::vector<std::size_t> keep;
    for (const Fragment& fr : frags)
        if (!fr.assigned) {
            keep.push_back(fr.column);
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
    for (std::size_t u : keep) {
        const Take::Span sp = take.unlabeled_span(u);
        out.add_unlabeled(take.unlabeled_names()[u], sp.first, std::vector<double>(sp.xyz, sp.xyz + 3 * sp.length));
    }
    return result;
}

}  // namespace facecap_pcl
