// SPDX-License-Identifier: MIT
// facecap_pcl: frame-by-frame cleaning with a fixed look-ahead.
#include "facecap_pcl/online.h"

#include <pcl/point_types.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <tuple>

#include "detail/kdtree.h"
#include "facecap_pcl/rigid_fit.h"

namespace facecap_pcl {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// A frame's labeled markers in mesh order (`to_mesh`: take marker -> mesh
// index): those with finite coordinates into `p`, flagged captured.
void to_mesh_order(const double* labeled, const std::vector<int>& to_mesh, std::vector<double>& p,
                   std::vector<std::uint8_t>& flags) {
    for (std::size_t m = 0; m < to_mesh.size(); ++m) {
        const int k = to_mesh[m];
        if (k < 0) continue;
        const double* src = labeled + 3 * m;
        if (std::isfinite(src[0]) && std::isfinite(src[1]) && std::isfinite(src[2])) {
            std::copy_n(src, 3, &p[3 * static_cast<std::size_t>(k)]);
            flags[static_cast<std::size_t>(k)] = kCaptured;
        }
    }
}

// The markers (mesh order) `flags` has not seen.
std::vector<int> missing_markers(const std::vector<std::uint8_t>& flags) {
    std::vector<int> missing;
    for (std::size_t i = 0; i < flags.size(); ++i)
        if (!flags[i]) missing.push_back(static_cast<int>(i));
    return missing;
}

// Where the markers missing from a frame are expected, for labeling: where
// a marker was in the last frame if it was seen there (the fragment goes
// on), else its neighbors' prediction plus its last local deformation.
struct ExpectedPositions {
    const LocalPredictor& predictor;
    const std::vector<double>& p;                 // the frame's markers (mesh order)
    const std::vector<double>* last_p;            // the last frame's (null: no last frame)
    const std::vector<std::uint8_t>* last_flags;  // its flags
    const Eigen::Matrix3d* last_head;             // its head rotation
    const std::vector<double>& held;              // each marker's local deformation (empty: none yet)
    std::vector<double> pred;                     // the expected positions, #M x 3

    // Marker i's expected position into pred; false where there is none.
    bool expect(int i) {
        const auto k = static_cast<std::size_t>(i);
        if (last_p && ((*last_flags)[k] & (kCaptured | kLabeled))) {
            std::copy_n(&(*last_p)[3 * k], 3, &pred[3 * k]);
            return true;
        }
        Eigen::Vector3d out;
        if (predictor.predict(i, p.data(), &out) > 0) {
            if (!held.empty() && last_p) out += *last_head * Eigen::Map<const Eigen::Vector3d>(&held[3 * k]);
            for (int c = 0; c < 3; ++c) pred[3 * k + static_cast<std::size_t>(c)] = out(c);
            return true;
        }
        return false;
    }
};

// (distance, marker, point) for each point of the cloud within `radius` of
// a missing marker's expected position, nearest first; `cloud_index` maps
// the cloud's points to the unlabeled points.
std::vector<std::tuple<double, int, int>> label_candidates(const detail::KdTree& tree,
                                                           const std::vector<int>& cloud_index,
                                                           const std::vector<int>& missing, double radius,
                                                           ExpectedPositions& expected) {
    std::vector<std::tuple<double, int, int>> pairs;  // distance, marker, point
    std::vector<int> idx;
    std::vector<float> d2;
    for (int i : missing) {
        if (!expected.expect(i)) continue;
        const double* p = &expected.pred[3 * static_cast<std::size_t>(i)];
        const pcl::PointXYZ query(static_cast<float>(p[0]), static_cast<float>(p[1]), static_cast<float>(p[2]));
        if (tree.radius_search(query, radius, idx, d2) > 0)
            for (std::size_t c = 0; c < idx.size(); ++c)
                pairs.emplace_back(std::sqrt(d2[c]), i, cloud_index[static_cast<std::size_t>(idx[c])]);
    }
    std::sort(pairs.begin(), pairs.end());
    return pairs;
}

// Labels unlabeled points near a missing marker's expected position,
// nearest pairs first: each point labels at most one marker, each marker
// takes at most one point (`radius`: label_radius mean edge lengths).
void label_points(ExpectedPositions& expected, const double* unlabeled, std::size_t num_unlabeled,
                  const std::vector<int>& missing, double radius, std::vector<double>& p,
                  std::vector<std::uint8_t>& flags) {
    pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
    std::vector<int> cloud_index;
    for (std::size_t u = 0; u < num_unlabeled; ++u) {
        const double* q = unlabeled + 3 * u;
        if (!(std::isfinite(q[0]) && std::isfinite(q[1]) && std::isfinite(q[2]))) continue;
        cloud->push_back(pcl::PointXYZ(static_cast<float>(q[0]), static_cast<float>(q[1]), static_cast<float>(q[2])));
        cloud_index.push_back(static_cast<int>(u));
    }
    if (cloud->empty()) return;
    detail::KdTree tree;
    tree.set_points(cloud);
    const auto pairs = label_candidates(tree, cloud_index, missing, radius, expected);
    std::vector<bool> used(num_unlabeled, false);
    for (const auto& [dist, i, u] : pairs) {
        if (used[static_cast<std::size_t>(u)] || flags[static_cast<std::size_t>(i)]) continue;
        used[static_cast<std::size_t>(u)] = true;
        std::copy_n(unlabeled + 3 * static_cast<std::size_t>(u), 3, &p[3 * static_cast<std::size_t>(i)]);
        flags[static_cast<std::size_t>(i)] = kLabeled;
    }
}

// The head's motion from the captured and labeled markers: the rigid fit
// of their reference positions onto them; false (head unchanged) with
// fewer than three.
bool fit_head(const MarkerMesh& mesh, const std::vector<double>& p, const std::vector<std::uint8_t>& flags,
              Eigen::Matrix3d& head, Eigen::Vector3d& head_t) {
    std::vector<int> use;
    for (std::size_t i = 0; i < flags.size(); ++i)
        if (flags[i]) use.push_back(static_cast<int>(i));
    if (use.size() < 3) return false;
    RowMatrixX3d src(static_cast<Eigen::Index>(use.size()), 3), dst(src.rows(), 3);
    for (std::size_t k = 0; k < use.size(); ++k) {
        src.row(static_cast<Eigen::Index>(k)) = mesh.reference().row(use[k]);
        for (int c = 0; c < 3; ++c)
            dst(static_cast<Eigen::Index>(k), c) =
                    p[3 * static_cast<std::size_t>(use[k]) + static_cast<std::size_t>(c)];
    }
    const RigidTransform h = horn_fit(src, dst);
    head = h.rotation;
    head_t = h.translation;
    return true;
}

// Local deformation d = R_head^T (p - p^) of each marker at the last
// frame it was captured or labeled, held while it is missing: a fill adds
// it to the prediction, so that the filled trajectory continues the
// captured one. It is computed when the marker goes missing, from the
// previous frame as it was before its fill (`prev_p`, `prev_head`,
// `prev_seen`): the same value as computing it at every frame for every
// marker, at a few predictions per frame. Into `held`, for the markers
// missing from this frame (`flags`).
void hold_deformations(const LocalPredictor& predictor, const std::vector<double>& prev_p,
                       const Eigen::Matrix3d& prev_head, const std::vector<std::uint8_t>& prev_seen,
                       const std::vector<std::uint8_t>& flags, std::vector<double>& held) {
    for (std::size_t i = 0; i < flags.size(); ++i) {
        if (!prev_seen[i] || (flags[i] & (kCaptured | kLabeled))) continue;
        Eigen::Vector3d out;
        if (predictor.predict(static_cast<int>(i), prev_p.data(), &out) == 0) continue;
        const Eigen::Vector3d d = prev_head.transpose() * (Eigen::Map<const Eigen::Vector3d>(&prev_p[3 * i]) - out);
        for (int c = 0; c < 3; ++c) held[3 * i + static_cast<std::size_t>(c)] = d(c);
    }
}

// Fills the missing markers with their neighbors' prediction plus their
// held deformation: two passes, the second using the first one's fills.
void fill_missing(const LocalPredictor& predictor, const std::vector<double>& held, const Eigen::Matrix3d& head,
                  std::vector<double>& p, std::vector<std::uint8_t>& flags) {
    const std::size_t nm = flags.size();
    for (int pass = 0; pass < 2; ++pass) {
        std::vector<std::pair<int, Eigen::Vector3d>> filled;
        for (std::size_t i = 0; i < nm; ++i) {
            if (std::isfinite(p[3 * i])) continue;
            Eigen::Vector3d out;
            if (predictor.predict(static_cast<int>(i), p.data(), &out) > 0)
                filled.emplace_back(static_cast<int>(i), out + head * Eigen::Map<const Eigen::Vector3d>(
                                                                              &held[3 * static_cast<std::size_t>(i)]));
        }
        for (const auto& [i, x] : filled) {
            for (int c = 0; c < 3; ++c) p[3 * static_cast<std::size_t>(i) + static_cast<std::size_t>(c)] = x(c);
            flags[static_cast<std::size_t>(i)] = kFilled;
        }
    }
}

// Positions in the head's frame, for the noise filter (NaN: missing).
std::vector<double> in_head_frame(const std::vector<double>& p, const Eigen::Matrix3d& head,
                                  const Eigen::Vector3d& head_t) {
    const std::size_t nm = p.size() / 3;
    std::vector<double> s(nm * 3, kNaN);
    for (std::size_t i = 0; i < nm; ++i) {
        if (!std::isfinite(p[3 * i])) continue;
        const Eigen::Vector3d x = head.transpose() * (Eigen::Map<const Eigen::Vector3d>(&p[3 * i]) - head_t);
        for (int c = 0; c < 3; ++c) s[3 * i + static_cast<std::size_t>(c)] = x(c);
    }
    return s;
}

}  // namespace

OnlineCleaner::OnlineCleaner(const Take& reference_take, const OnlineOptions& options, const MarkerMesh* mesh)
    : names_(reference_take.names()),
      units_(reference_take.units()),
      mesh_(mesh ? *mesh : MarkerMesh::from_take(reference_take)),
      predictor_(mesh_, parse_frame_method(options.frame_method)),
      options_(options) {
    check_coordinates(reference_take, "OnlineCleaner");
    if (options.lookahead < 0 || options.history < 0)
        throw std::invalid_argument("OnlineOptions: lookahead and history must be >= 0");
    if (!(options.label_radius > 0.0)) throw std::invalid_argument("OnlineOptions: label_radius must be > 0");
    to_mesh_.assign(names_.size(), -1);
    for (std::size_t k = 0; k < mesh_.names().size(); ++k)
        to_mesh_[reference_take.marker_index(mesh_.names()[k])] = static_cast<int>(k);
    // Gaussian weights over [-history, lookahead], sigma a third of the span.
    const int span = options.history + options.lookahead;
    const double sigma = std::max(1.0, span / 3.0);
    for (int k = -options.history; k <= options.lookahead; ++k)
        weights_.push_back(std::exp(-0.5 * (k / sigma) * (k / sigma)));
}

std::optional<OnlineFrame> OnlineCleaner::push(const double* labeled, const double* unlabeled,
                                               std::size_t num_unlabeled) {
    const std::size_t nm = mesh_.names().size();
    // Before anything is held: a refused frame leaves the cleaner as it was.
    const std::string what = "OnlineCleaner.push (frame " + std::to_string(pushed_) + ")";
    check_coordinates(labeled, names_.size(), units_, names_, what);
    if (unlabeled) check_coordinates(unlabeled, num_unlabeled, units_, {}, what + ", unlabeled");
    Pending f;
    f.index = pushed_++;
    f.p.assign(nm * 3, kNaN);
    f.flags.assign(nm, 0);
    to_mesh_order(labeled, to_mesh_, f.p, f.flags);
    const std::vector<int> missing = missing_markers(f.flags);

    // 1. Label: unlabeled points near a missing marker's prediction, nearest first.
    const Pending* last = window_.empty() ? nullptr : &window_.back();
    ExpectedPositions expected{predictor_,
                               f.p,
                               last ? &last->p : nullptr,
                               last ? &last->flags : nullptr,
                               last ? &last->head : nullptr,
                               held_,
                               std::vector<double>(nm * 3, kNaN)};
    if (options_.label && num_unlabeled > 0 && !missing.empty())
        label_points(expected, unlabeled, num_unlabeled, missing, options_.label_radius * mesh_.mean_edge_length(), f.p,
                     f.flags);

    if (!fit_head(mesh_, f.p, f.flags, f.head, f.head_t) && last) {
        f.head = last->head;
        f.head_t = last->head_t;
    }

    // Each marker's local deformation, held while it is missing (hold_deformations).
    if (held_.empty()) held_.assign(nm * 3, 0.0);
    if (options_.fill) {
        if (!prev_p_.empty()) hold_deformations(predictor_, prev_p_, prev_head_, prev_seen_, f.flags, held_);
        prev_p_ = f.p;
        prev_head_ = f.head;
        prev_seen_.resize(nm);
        for (std::size_t i = 0; i < nm; ++i) prev_seen_[i] = (f.flags[i] & (kCaptured | kLabeled)) != 0;
        // 2. Fill.
        fill_missing(predictor_, held_, f.head, f.p, f.flags);
    }

    f.s = in_head_frame(f.p, f.head, f.head_t);
    window_.push_back(std::move(f));
    const long due = pushed_ - 1 - options_.lookahead;
    if (due < 0) return std::nullopt;
    const std::size_t slot = static_cast<std::size_t>(due - window_.front().index);
    OnlineFrame out = emit(slot);
    while (!window_.empty() && window_.front().index < due + 1 - options_.history) window_.pop_front();
    return out;
}

OnlineFrame OnlineCleaner::emit(std::size_t slot) {
    const Pending& f = window_[slot];
    const std::size_t nm = mesh_.names().size();
    OnlineFrame out;
    out.index = f.index;
    out.positions.assign(names_.size() * 3, kNaN);
    out.flags.assign(names_.size(), 0);
    std::vector<double> p = f.p;
    std::vector<std::uint8_t> flags = f.flags;
    if (options_.denoise) {
        for (std::size_t i = 0; i < nm; ++i) {
            if (!std::isfinite(f.s[3 * i])) continue;
            Eigen::Vector3d sum = Eigen::Vector3d::Zero();
            double wsum = 0.0;
            for (std::size_t s = 0; s < window_.size(); ++s) {
                const long offset = window_[s].index - f.index;
                if (offset < -options_.history || offset > options_.lookahead) continue;
                const double* x = &window_[s].s[3 * i];
                if (!std::isfinite(x[0])) continue;
                const double w = weights_[static_cast<std::size_t>(offset + options_.history)];
                sum += w * Eigen::Map<const Eigen::Vector3d>(x);
                wsum += w;
            }
            const Eigen::Vector3d x = f.head * (sum / wsum) + f.head_t;
            for (int c = 0; c < 3; ++c) p[3 * i + static_cast<std::size_t>(c)] = x(c);
            flags[i] |= kFiltered;
        }
    }
    for (std::size_t m = 0; m < names_.size(); ++m) {
        const int k = to_mesh_[m];
        if (k < 0) continue;
        std::copy_n(&p[3 * static_cast<std::size_t>(k)], 3, &out.positions[3 * m]);
        out.flags[m] = flags[static_cast<std::size_t>(k)];
    }
    ++emitted_;
    last_ = out;
    return out;
}

std::vector<OnlineFrame> OnlineCleaner::flush() {
    std::vector<OnlineFrame> out;
    while (emitted_ < pushed_) {
        const long due = emitted_;
        out.push_back(emit(static_cast<std::size_t>(due - window_.front().index)));
        while (!window_.empty() && window_.front().index < due + 1 - options_.history) window_.pop_front();
    }
    return out;
}

}  // namespace facecap_pcl
