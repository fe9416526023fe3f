// SPDX-License-Identifier: MIT
// facecap_pcl: greedy labeling with whole-span consistency.
#include "facecap_pcl/labeling.h"

#include <omp.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <limits>
#include <optional>
#include <stdexcept>
#include <utility>

#include "detail/carried_offset.h"
#include "detail/frame_batch.h"
#include "detail/frame_gather.h"
#include "detail/frame_memo.h"
#include "detail/kdtree.h"
#include "detail/labeling.h"
#include "detail/labeling_rounds.h"
#include "detail/labeling_swaps.h"
#include "facecap_pcl/local_coords.h"
#include "facecap_pcl/point_cloud.h"

namespace facecap_pcl {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

using detail::Candidate;
using detail::Evaluation;
using detail::Fragment;
using detail::IncrementalRounds;
using detail::Probe;
using detail::ProbeIndex;
using detail::Run;

struct Proposal {
    double mean;
    std::size_t fragment;
    int marker;  // mesh index
};

// How the rounds treat what the rounds before them found.
enum class Rounds {
    kIncremental,     // each round searches again only where the joins since changed the take
    kRedoEverything,  // each round searches and judges everything again (detail::label_redoing_rounds)
};

// What every step of the labeler reads: the take the fragments come from,
// the take they are joined into, the mesh with its take columns, the
// predictor, the options and the distances made from them.
struct LabelContext {
    const Take& take;  // the fragments are read from it
    Take& out;         // the labeled take: the fragments joined, then back the ones nobody took
    const MarkerMesh& mesh;
    const std::vector<int>& cols;  // the take column of each mesh marker
    const LocalPredictor& pred;
    const LabelOptions& o;
    double thr;     // a candidate's distance to an estimate (threshold_ratio), take units
    double accept;  // a whole span's mean distance (accept_ratio), take units
    int threads;
};

void check_label_options(const LabelOptions& o) {
    if (!(o.threshold_ratio > 0.0)) throw std::invalid_argument("threshold_ratio must be positive");
    if (o.min_neighbors < 1) throw std::invalid_argument("min_neighbors must be at least 1");
    if (o.swap_check_stride < 1) throw std::invalid_argument("swap_check_stride must be at least 1");
}

// The take's unlabeled fragments with their present frames; those with none are left out.
std::vector<Fragment> collect_fragments(const Take& take) {
    std::vector<Fragment> frags;
    for (std::size_t u = 0; u < take.num_unlabeled(); ++u) {
        Fragment fr;
        fr.column = u;
        const Take::Span sp = take.unlabeled_span(u);
        for (std::size_t f = sp.first; f < sp.end(); ++f)
            if (detail::finite3(sp.xyz + 3 * (f - sp.first))) fr.frames.push_back(f);
        if (!fr.frames.empty()) frags.push_back(std::move(fr));
    }
    return frags;
}

// The present samples of each mesh marker in the labeled take as runs of
// frames [first, last], in frame order, kept up to date as fragments are joined.
class TrackRuns {
public:
    TrackRuns(const Take& out, const std::vector<int>& cols, int threads) : runs_(cols.size()) {
        const std::size_t mm = cols.size(), nf = out.num_frames();
#pragma omp parallel for schedule(static) num_threads(threads)
        for (std::size_t i = 0; i < mm; ++i)
            for (std::size_t f = 0; f < nf; ++f)
                if (out.present(f, cols[i])) {
                    if (!runs_[i].empty() && runs_[i].back().second + 1 == f)
                        runs_[i].back().second = f;
                    else
                        runs_[i].emplace_back(f, f);
                }
    }

    // Mesh marker i's runs.
    const std::vector<Run>& of(std::size_t i) const { return runs_[i]; }

    // The frames of a fragment joined to mesh marker i.
    void add(std::size_t i, const std::vector<std::size_t>& frames) {
        std::vector<Run>& r = runs_[i];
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
    }

private:
    std::vector<std::vector<Run>> runs_;
};

// predict(i, ...) reads only i's neighbors and theirs: a frame of the
// labeled take in mesh order needs only those (and i) gathered, into #M x 3
// entries (the others keep what they held).
class RingGather {
public:
    RingGather(const MarkerMesh& mesh, const Take& out, const std::vector<int>& cols)
        : out_(out), cols_(cols), ring2_(cols.size()) {
        for (std::size_t i = 0; i < cols.size(); ++i) {
            std::vector<int>& r = ring2_[i];
            r.push_back(static_cast<int>(i));
            for (int j : mesh.neighbors(i)) {
                r.push_back(j);
                for (int k : mesh.neighbors(static_cast<std::size_t>(j))) r.push_back(k);
            }
            std::sort(r.begin(), r.end());
            r.erase(std::unique(r.begin(), r.end()), r.end());
        }
    }

    // Marker i's 2-ring at frame f, into q.
    void gather(int i, std::size_t f, std::vector<double>& q) const {
        q.resize(3 * cols_.size());
        for (int k : ring2_[static_cast<std::size_t>(i)]) {
            const auto x = out_.at(f, static_cast<std::size_t>(cols_[static_cast<std::size_t>(k)]));
            for (int c = 0; c < 3; ++c) q[3 * static_cast<std::size_t>(k) + static_cast<std::size_t>(c)] = x(c);
        }
    }

private:
    const Take& out_;
    const std::vector<int>& cols_;
    std::vector<std::vector<int>> ring2_;
};

using detail::CarriedOffset;

// A marker's local deformation d = p - p^ carried across a gap from its
// labeled samples next to it, at most `horizon` frames away
// (LabelOptions::continuity_s). deformation_at's answers are kept per
// thread: the probes across a gap of a marker, and its whole-span checks,
// all ask for the deformation at the gap's two ends. An answer holds until
// a fragment is joined at its frame (changed).
class DeformationCarry {
public:
    DeformationCarry(const TrackRuns& runs, const RingGather& ring, const LocalPredictor& pred, std::size_t frames,
                     std::size_t markers, int threads, long horizon, int min_neighbors)
        : runs_(runs),
          ring_(ring),
          pred_(pred),
          horizon_(horizon),
          min_neighbors_(min_neighbors),
          deformations_(frames, markers, threads) {}

    // The offset of marker i (mesh index) over [first, last].
    CarriedOffset offset_for(int i, std::size_t first, std::size_t last) const {
        CarriedOffset off;
        if (horizon_ <= 0) return off;
        const std::vector<Run>& r = runs_.of(static_cast<std::size_t>(i));
        // The last present frame before `first`, and the first after `last`.
        auto it = std::lower_bound(r.begin(), r.end(), first, [](const Run& a, std::size_t f) { return a.first < f; });
        if (it != r.begin()) {
            const std::size_t f = std::min(std::prev(it)->second, first - 1);
            if (static_cast<long>(first) - static_cast<long>(f) <= horizon_ && deformation_at(i, f, &off.d0))
                off.f0 = static_cast<long>(f);
        }
        auto jt = std::upper_bound(r.begin(), r.end(), last, [](std::size_t f, const Run& a) { return f < a.second; });
        if (jt != r.end()) {
            const std::size_t f = std::max(jt->first, last + 1);
            if (static_cast<long>(f) - static_cast<long>(last) <= horizon_ && deformation_at(i, f, &off.d1))
                off.f1 = static_cast<long>(f);
        }
        return off;
    }

    // Frame f of the labeled take changed: its deformations are made again.
    void changed(std::size_t f) { deformations_.changed(f); }

private:
    // d = p - p^ of marker i at frame f (a labeled sample), or false.
    bool deformation_at(int i, std::size_t f, Eigen::Vector3d* d) const {
        return deformations_.get(omp_get_thread_num(), f, static_cast<std::size_t>(i), d, [&](Eigen::Vector3d* made) {
            thread_local std::vector<double> q_tls;
            std::vector<double>& q = q_tls;  // (one lookup of the thread's storage)
            ring_.gather(i, f, q);
            Eigen::Vector3d p;
            if (pred_.predict(i, q.data(), &p) < min_neighbors_) return false;
            *made = Eigen::Map<const Eigen::Vector3d>(&q[3 * i]) - p;
            return true;
        });
    }

    const TrackRuns& runs_;
    const RingGather& ring_;
    const LocalPredictor& pred_;
    const long horizon_;
    const int min_neighbors_;
    mutable detail::FrameMemo<Eigen::Vector3d> deformations_;  // safe to ask from several threads
};

// The whole-span check of a fragment as a mesh marker, against the labeled
// take as it is; from several threads at once.
class FragmentJudge {
public:
    FragmentJudge(const LabelContext& cx, const RingGather& ring, const DeformationCarry& carry)
        : cx_(cx), ring_(ring), carry_(carry) {}

    // Whole-span check of fragment fr as marker i (mesh index).
    Evaluation evaluate(const Fragment& fr, int i) const {
        for (std::size_t g : fr.frames)
            if (cx_.out.present(g, cx_.cols[i])) {
                Evaluation ev;
                ev.reason = "overlaps the trajectory of its nearest marker in time";
                return ev;
            }
        return verdict(fr, fit_over_span(fr, i));
    }

private:
    // Over a fragment's frames where marker i could be estimated: the count,
    // and per hypothesis the samples farther than thr and the sum of the
    // distances. Two hypotheses: the plain estimate p^ (the paper), and p^
    // plus the deformation carried across the gap. d depends on which
    // neighbors gave p^, so the carried one can be worse: the better one is
    // judged.
    struct SpanFit {
        std::size_t n_eval = 0, n_out[2] = {0, 0};
        double sum[2] = {0.0, 0.0};
    };

    SpanFit fit_over_span(const Fragment& fr, int i) const {
        const CarriedOffset off = carry_.offset_for(i, fr.frames.front(), fr.frames.back());
        const bool has_off = off.f0 >= 0 || off.f1 >= 0;
        SpanFit fit;
        // Four frames at a time (their fits side by side), taken in order.
        std::array<std::vector<double>, 4> pos;
        const int targets[4] = {i, i, i, i};
        for (std::size_t q0 = 0; q0 < fr.frames.size(); q0 += 4) {
            const std::size_t n = std::min<std::size_t>(4, fr.frames.size() - q0);
            const double* at[4];
            Eigen::Vector3d p[4];
            int count[4];
            for (std::size_t k = 0; k < n; ++k) ring_.gather(i, fr.frames[q0 + k], pos[k]), at[k] = pos[k].data();
            detail::PredictorBatches::predict_many(cx_.pred, n, targets, at, p, count);
            for (std::size_t k = 0; k < n; ++k) {
                if (count[k] < cx_.o.min_neighbors) continue;
                const std::size_t g = fr.frames[q0 + k];
                const Eigen::Vector3d x = cx_.take.unlabeled_at(g, fr.column);
                const double d0 = (x - p[k]).norm();
                const double d1 = has_off ? (x - p[k] - off.at(g)).norm() : d0;
                ++fit.n_eval;
                fit.n_out[0] += d0 > cx_.thr;
                fit.n_out[1] += d1 > cx_.thr;
                fit.sum[0] += d0;
                fit.sum[1] += d1;
            }
        }
        return fit;
    }

    // The better hypothesis passes with enough frames checked, few of them
    // beyond the threshold, and a mean distance within `accept`.
    Evaluation verdict(const Fragment& fr, const SpanFit& fit) const {
        const LabelOptions& o = cx_.o;
        Evaluation ev;
        const int h = fit.sum[1] < fit.sum[0] ? 1 : 0;
        ev.mean = fit.n_eval ? fit.sum[h] / static_cast<double>(fit.n_eval) : kNaN;
        const double need =
                std::max(std::min<double>(o.min_evidence_frames, fr.frames.size()), o.min_evidence * fr.frames.size());
        if (fit.n_eval == 0 || static_cast<double>(fit.n_eval) < need) {
            ev.reason = "too few frames where its nearest marker could be estimated";
            return ev;
        }
        if (static_cast<double>(fit.n_out[h]) > o.max_outlier_fraction * fit.n_eval || !(ev.mean <= cx_.accept)) {
            ev.reason = "drifts away from its nearest marker's estimate over its span";
            return ev;
        }
        ev.ok = true;
        return ev;
    }

    const LabelContext& cx_;
    const RingGather& ring_;
    const DeformationCarry& carry_;
};

// Keeps the best candidate fragment fr has met (marker i, judged ev), for
// its rejection report, and the latest mean distance to each marker judged.
void note(Fragment& fr, int i, const Evaluation& ev) {
    if (std::isfinite(ev.mean)) {
        const auto it = std::find_if(fr.judged.begin(), fr.judged.end(), [i](const auto& j) { return j.first == i; });
        if (it == fr.judged.end())
            fr.judged.emplace_back(i, ev.mean);
        else
            it->second = ev.mean;
    }
    if (fr.nearest < 0 || (std::isfinite(ev.mean) && !(ev.mean >= fr.nearest_mean))) {
        fr.nearest = i;
        fr.nearest_mean = ev.mean;
        fr.reason = ev.ok ? "another fragment fits its marker better" : ev.reason;
    }
}

// One thread's buffers for the probe searches.
struct ProbeScratch {
    detail::KdTree tree;
    // The tree keeps its own copy of the points: one cloud per thread serves every probe.
    const pcl::PointCloud<pcl::PointXYZ>::Ptr cloud{new pcl::PointCloud<pcl::PointXYZ>};
    std::vector<std::size_t> ids;  // the fragment of each point of the cloud
    std::vector<int> hits;
    std::vector<float> sqd;
    std::vector<double> frame_pos;  // the probe frame of the labeled take, mesh order
    std::vector<int> missing, counts;
    std::vector<Eigen::Vector3d> estimates;
    std::vector<const double*> frame_of;
};

// The rounds of the labeling. Each round searches the probes that
// IncrementalRounds names (search_probes), judges the pairs they found
// (judge_pairs, FragmentJudge) and joins the best proposals
// (accept_proposals), until a round joins nothing.
class Labeler {
public:
    Labeler(const LabelContext& cx, std::vector<Fragment>& frags, LabelReport& rep)
        : cx_(cx),
          frags_(frags),
          rep_(rep),
          stride_(std::max<std::size_t>(1,
                                        static_cast<std::size_t>(std::lround(cx.o.probe_interval_s * cx.take.rate())))),
          horizon_(std::lround(cx.o.continuity_s * cx.take.rate())),
          runs_(cx.out, cx.cols, cx.threads),
          ring_(cx.mesh, cx.out, cx.cols),
          carry_(runs_, ring_, cx.pred, cx.take.num_frames(), cx.cols.size(), cx.threads, horizon_, cx.o.min_neighbors),
          judge_(cx, ring_, carry_),
          index_(detail::build_probe_index(cx.take, frags, stride_)),
          incremental_(index_.probes.size(), frags.size(), cx.cols.size()) {}

    void run(const ProgressFn& progress, Rounds rounds) {
        const std::size_t reach = static_cast<std::size_t>(std::max(horizon_, 0L));
        for (int round = 0; round < cx_.o.max_rounds; ++round) {
            ++rep_.rounds;
            if (rounds == Rounds::kRedoEverything) incremental_.redo_everything(round);
            const std::vector<std::size_t> to_search = incremental_.probes_to_search(index_.probes);
            ProgressTicker ticker(progress, "label (round " + std::to_string(round + 1) + ")", to_search.size());
            search_probes(to_search, ticker);
            const std::vector<Proposal> proposals =
                    judge_pairs(incremental_.pairs_to_judge(index_.probes, frags_, round), round);
            const std::vector<Run> joined = accept_proposals(proposals);
            if (joined.empty()) break;
            incremental_.mark_changed_windows(joined, index_, frags_, reach, round);
        }
    }

private:
    // The probes of `to_search` searched again, in parallel; each keeps what it found.
    void search_probes(const std::vector<std::size_t>& to_search, ProgressTicker& ticker) {
        std::vector<std::vector<Candidate>> found_at(to_search.size());
        std::atomic<std::size_t> probes_done{0};
#pragma omp parallel num_threads(cx_.threads)
        {
            ProbeScratch buf;
#pragma omp for schedule(dynamic, 16)
            for (std::size_t s = 0; s < to_search.size(); ++s) {
                if (omp_get_thread_num() == 0) ticker.tick(probes_done.load());
                ++probes_done;
                search_probe(index_.probes[to_search[s]], buf, found_at[s]);
            }
        }
        for (std::size_t s = 0; s < to_search.size(); ++s) {
            Probe& pr = index_.probes[to_search[s]];
            pr.found = std::move(found_at[s]);
            incremental_.searched(to_search[s], !pr.found.empty());
        }
    }

    // The search at a probe frame: the unassigned fragments present there
    // within thr (a k-d tree of them) of the estimate of a missing marker,
    // plain and with the deformation carried across its gap; the pairs
    // found go to `found`.
    void search_probe(const Probe& pr, ProbeScratch& buf, std::vector<Candidate>& found) const {
        const std::size_t f = pr.frame;
        buf.cloud->clear();
        buf.ids.clear();
        for (std::size_t k : pr.present) {
            if (frags_[k].assigned) continue;
            const Eigen::Vector3d v = cx_.take.unlabeled_at(f, frags_[k].column);
            buf.cloud->push_back(
                    pcl::PointXYZ(static_cast<float>(v.x()), static_cast<float>(v.y()), static_cast<float>(v.z())));
            buf.ids.push_back(k);
        }
        if (buf.ids.empty()) return;
        detail::gather_frame(cx_.out, cx_.cols, f, buf.frame_pos);
        estimate_missing(buf);
        bool built = false;
        for (std::size_t q = 0; q < buf.missing.size(); ++q) {
            const int mi = buf.missing[q];
            if (buf.counts[q] < cx_.o.min_neighbors) continue;
            if (!built) {  // the tree, only for a frame with an estimate to search around
                buf.tree.set_points(buf.cloud);
                built = true;
            }
            const Eigen::Vector3d& p = buf.estimates[q];
            const CarriedOffset off = carry_.offset_for(mi, f, f);
            for (const Eigen::Vector3d& e : {Eigen::Vector3d(p), Eigen::Vector3d(p + off.at(f))}) {
                const pcl::PointXYZ pt(static_cast<float>(e.x()), static_cast<float>(e.y()), static_cast<float>(e.z()));
                if (buf.tree.radius_search(pt, cx_.thr, buf.hits, buf.sqd) > 0)
                    for (int h : buf.hits) found.emplace_back(buf.ids[static_cast<std::size_t>(h)], mi);
                if (off.f0 < 0 && off.f1 < 0) break;
            }
        }
    }

    // The estimates of the missing markers of buf.frame_pos that have
    // enough present neighbors, their fits side by side.
    void estimate_missing(ProbeScratch& buf) const {
        buf.missing.clear();
        for (std::size_t i = 0; i < cx_.cols.size(); ++i) {
            const int mi = static_cast<int>(i);
            if (detail::finite3(&buf.frame_pos[3 * i])) continue;
            if (cx_.pred.present_neighbors(mi, buf.frame_pos.data()) < cx_.o.min_neighbors) continue;
            buf.missing.push_back(mi);
        }
        buf.estimates.resize(buf.missing.size());
        buf.counts.resize(buf.missing.size());
        buf.frame_of.assign(buf.missing.size(), buf.frame_pos.data());
        detail::PredictorBatches::predict_many(cx_.pred, buf.missing.size(), buf.missing.data(), buf.frame_of.data(),
                                               buf.estimates.data(), buf.counts.data());
    }

    // The pairs judged (FragmentJudge), in parallel; then, in their order,
    // each judgement noted and the fit ones proposed, best total fit first.
    std::vector<Proposal> judge_pairs(const std::vector<Candidate>& pairs, int round) {
        std::vector<Evaluation> evals(pairs.size());
#pragma omp parallel for schedule(dynamic) num_threads(cx_.threads)
        for (std::size_t k = 0; k < pairs.size(); ++k)
            evals[k] = judge_.evaluate(frags_[pairs[k].first], pairs[k].second);
        std::vector<Proposal> proposals;
        for (std::size_t k = 0; k < pairs.size(); ++k) {
            incremental_.judged(pairs[k], round, evals[k]);
            note(frags_[pairs[k].first], pairs[k].second, evals[k]);
            if (evals[k].ok) proposals.push_back({evals[k].mean, pairs[k].first, pairs[k].second});
        }
        // The best total fit wins a contested fragment or marker.
        std::sort(proposals.begin(), proposals.end(), [](const Proposal& a, const Proposal& b) {
            return a.mean < b.mean || (a.mean == b.mean && a.fragment < b.fragment);
        });
        return proposals;
    }

    // The proposals accepted in order: each whose fragment is still
    // unassigned and whose marker has no sample in the fragment's frames is
    // joined. The spans joined.
    std::vector<Run> accept_proposals(const std::vector<Proposal>& proposals) {
        std::vector<Run> joined;
        for (const Proposal& pr : proposals) {
            Fragment& fr = frags_[pr.fragment];
            if (fr.assigned) continue;
            const std::size_t m = static_cast<std::size_t>(cx_.cols[pr.marker]);
            bool overlap = false;
            for (std::size_t g : fr.frames) overlap |= cx_.out.present(g, m);
            if (overlap) continue;
            join(fr, pr, m);
            joined.emplace_back(fr.frames.front(), fr.frames.back());
        }
        return joined;
    }

    // Fragment fr joined to take column m (the marker of proposal pr): its
    // samples into the labeled take, then the marker's runs, the probes
    // fr owned and the report.
    void join(Fragment& fr, const Proposal& pr, std::size_t m) {
        const std::size_t nm = cx_.take.num_markers();
        for (std::size_t g : fr.frames) {
            cx_.out.at(g, m) = cx_.take.unlabeled_at(g, fr.column);
            cx_.out.flags()[g * nm + m] = kLabeled;
            carry_.changed(g);  // the frame's deformations are made again
        }
        runs_.add(static_cast<std::size_t>(pr.marker), fr.frames);
        fr.assigned = true;
        for (std::size_t q : index_.probes_of[pr.fragment])
            if (--index_.probes[q].owners == 0) incremental_.released(q);
        rep_.labeled_samples += fr.frames.size();
        LabelAssignment a{cx_.take.unlabeled_names()[fr.column],
                          cx_.take.names()[m],
                          fr.frames.front(),
                          fr.frames.back(),
                          fr.frames.size(),
                          pr.mean,
                          "",
                          kNaN};
        runner_up(fr, pr.marker, &a);
        rep_.assignments.push_back(a);
    }

    // The next best marker fragment fr was judged against, other than the
    // one it joined (mesh index `joined`), into a's second_marker and margin.
    void runner_up(const Fragment& fr, int joined, LabelAssignment* a) const {
        int second = -1;
        double second_mean = kNaN;
        for (const auto& [i, mean] : fr.judged)
            if (i != joined && !(mean >= second_mean)) second = i, second_mean = mean;
        if (second < 0) return;
        a->second_marker = cx_.mesh.names()[static_cast<std::size_t>(second)];
        a->margin = second_mean - a->mean_distance;
    }

    const LabelContext& cx_;
    std::vector<Fragment>& frags_;
    LabelReport& rep_;
    const std::size_t stride_;  // between probe frames (probe_interval_s)
    const long horizon_;        // continuity_s, in frames
    TrackRuns runs_;
    const RingGather ring_;
    DeformationCarry carry_;
    const FragmentJudge judge_;
    ProbeIndex index_;
    IncrementalRounds incremental_;
};

// The fragments nobody took go back to the labeled take, each with its
// rejection (the best candidate it met).
void return_unassigned(const LabelContext& cx, const std::vector<Fragment>& frags, LabelReport& rep) {
    for (const Fragment& fr : frags)
        if (!fr.assigned) {
            const Take::Span sp = cx.take.unlabeled_span(fr.column);
            cx.out.add_unlabeled(cx.take.unlabeled_names()[fr.column], sp.first,
                                 std::vector<double>(sp.xyz, sp.xyz + 3 * sp.length));
            LabelRejection rj;
            rj.fragment = cx.take.unlabeled_names()[fr.column];
            rj.first = fr.frames.front();
            rj.last = fr.frames.back();
            rj.samples = fr.frames.size();
            rj.reason = fr.reason;
            rj.nearest_marker = fr.nearest >= 0 ? cx.mesh.names()[fr.nearest] : "";
            rj.nearest_mean_distance = fr.nearest_mean;
            rep.rejections.push_back(rj);
        }
}

// label, with the scan of the coordinates where `check`: swaps undone
// (detail::fix_swaps), then the fragments joined round by round (Labeler).
LabelResult label_impl(const Take& take, const MarkerMesh* mesh_in, const LabelOptions& o, const ProgressFn& progress,
                       bool check, Rounds rounds = Rounds::kIncremental) {
    check_label_options(o);
    if (check) check_coordinates(take, "label");
    // The fragments are read from `take`; `out` gets back the ones nobody took.
    LabelResult result{take.without_unlabeled(), {}};
    Take& out = result.take;
    LabelReport& rep = result.report;
    std::optional<MarkerMesh> own;
    if (!mesh_in) own = MarkerMesh::from_take(take);
    const MarkerMesh& mesh = mesh_in ? *mesh_in : *own;
    const std::vector<int> cols = mesh_to_take_columns(mesh, take);
    const LocalPredictor pred(mesh, parse_frame_method(o.frame_method), parse_weighting(o.weighting));
    const double thr = o.threshold_ratio * mesh.mean_edge_length();
    const double accept = o.accept_ratio * mesh.mean_edge_length();
    rep.threshold = thr;
    rep.units = take.units();
    const int threads = o.threads > 0 ? o.threads : omp_get_max_threads();
    if (o.fix_swaps)
        rep.swaps = detail::fix_swaps(out, mesh, cols, pred, thr, o.min_neighbors, o.swap_check_stride, threads,
                                      &rep.swap_check_frames);
    const LabelContext cx{take, out, mesh, cols, pred, o, thr, accept, threads};
    std::vector<Fragment> frags = collect_fragments(take);
    Labeler(cx, frags, rep).run(progress, rounds);
    return_unassigned(cx, frags, rep);
    return result;
}

}  // namespace

LabelResult label(const Take& take, const MarkerMesh* mesh, const LabelOptions& options, const ProgressFn& progress) {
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
