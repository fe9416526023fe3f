// SPDX-License-Identifier: MIT
// facecap_pcl: gap filling.
#include "facecap_pcl/gap_filling.h"

#include <algorithm>
#include <cmath>
#include <optional>
#include <stdexcept>

#include "facecap_pcl/local_coords.h"

namespace facecap_pcl {
namespace {

struct BlendGap {
    std::size_t first = 0, end = 0;  // [first, end)
    Eigen::Vector3d d0 = Eigen::Vector3d::Zero(), d1 = Eigen::Vector3d::Zero();
    bool has0 = false, has1 = false;

    // The local deformation d interpolated across the gap from its ends
    // (constant from the one end an edge gap has; zero with neither).
    Eigen::Vector3d offset(std::size_t f) const {
        if (has0 && has1) {
            const double t = static_cast<double>(f - first + 1) / static_cast<double>(end - first + 1);
            return (1.0 - t) * d0 + t * d1;
        }
        if (has0) return d0;
        if (has1) return d1;
        return Eigen::Vector3d::Zero();
    }
};

std::size_t gap_limit(const Take& take, const GapFillOptions& o) {
    std::size_t limit = 0;
    if (o.max_gap_frames > 0) limit = static_cast<std::size_t>(o.max_gap_frames);
    if (o.max_gap_s > 0.0) {
        const auto s = static_cast<std::size_t>(std::floor(o.max_gap_s * take.rate() + 1e-9));
        limit = limit == 0 ? std::max<std::size_t>(s, 1) : std::min(limit, std::max<std::size_t>(s, 1));
    }
    return limit;
}

void fill_temporal(const Take& in, Take& out, const std::vector<Gap>& gaps, bool spline,
                   const std::vector<bool>& blocked_gap) {
    for (std::size_t g = 0; g < gaps.size(); ++g) {
        const Gap& gap = gaps[g];
        if (!gap.interior || blocked_gap[g]) continue;
        const std::size_t m = gap.marker, a = gap.first - 1, b = gap.first + gap.length;
        const Eigen::Vector3d p0 = in.at(a, m), p1 = in.at(b, m);
        const double h = static_cast<double>(b - a);
        Eigen::Vector3d m0 = (p1 - p0), m1 = (p1 - p0);  // per gap span
        if (spline) {
            if (a >= 1 && in.present(a - 1, m)) m0 = (p0 - in.at(a - 1, m)) * h;
            if (b + 1 < in.num_frames() && in.present(b + 1, m)) m1 = (in.at(b + 1, m) - p1) * h;
        }
        for (std::size_t f = gap.first; f < b; ++f) {
            const double t = static_cast<double>(f - a) / h;
            Eigen::Vector3d v;
            if (spline) {
                const double t2 = t * t, t3 = t2 * t;
                v = (2 * t3 - 3 * t2 + 1) * p0 + (t3 - 2 * t2 + t) * m0 + (-2 * t3 + 3 * t2) * p1 +
                    (t3 - t2) * m1;
            } else {
                v = (1.0 - t) * p0 + t * p1;
            }
            out.at(f, m) = v;
            out.flags()[f * out.num_markers() + m] = kFilled;
        }
    }
}

}  // namespace

GapFillResult fill_gaps(const Take& take, const MarkerMesh* mesh_in, const GapFillOptions& options,
                        const ProgressFn& progress) {
    ProgressTicker ticker(progress, "fill", take.num_frames());
    const std::string& method = options.method;
    if (method != "local" && method != "park2010" && method != "linear" && method != "spline")
        throw std::invalid_argument("unknown gap-fill method '" + method +
                                    "' (expected local, park2010, linear or spline)");
    if (options.min_neighbors < 1)
        throw std::invalid_argument("min_neighbors must be at least 1");
    GapFillResult result{take, {}};
    Take& out = result.take;
    GapFillReport& report = result.report;
    report.method = method;
    const std::size_t nm = take.num_markers(), nf = take.num_frames();
    const std::vector<Gap> gaps = find_gaps(take);
    const std::size_t limit = gap_limit(take, options);
    std::vector<bool> blocked_gap(gaps.size(), false);
    std::vector<std::uint8_t> blocked(nf * nm, 0);
    for (std::size_t g = 0; g < gaps.size(); ++g)
        if (limit > 0 && gaps[g].length > limit) {
            blocked_gap[g] = true;
            for (std::size_t f = gaps[g].first; f < gaps[g].first + gaps[g].length; ++f)
                blocked[f * nm + gaps[g].marker] = 1;
        }
    std::vector<bool> in_mesh(nm, false);
    if (method == "linear" || method == "spline") {
        fill_temporal(take, out, gaps, method == "spline", blocked_gap);
    } else if (!gaps.empty()) {
        std::optional<MarkerMesh> own;
        if (!mesh_in) own = MarkerMesh::from_take(take);
        const MarkerMesh& mesh = mesh_in ? *mesh_in : *own;
        const std::vector<int> cols = mesh_to_take_columns(mesh, take);
        const std::size_t mm = cols.size();
        for (int c : cols) in_mesh[c] = true;
        const FrameMethod fm = options.frame_method.empty()
                                       ? (method == "local" ? FrameMethod::kFit : FrameMethod::kLipman)
                                       : parse_frame_method(options.frame_method);
        const NeighborWeighting wt =
                options.weighting.empty()
                        ? (method == "local" ? NeighborWeighting::kResidual : NeighborWeighting::kUniform)
                        : parse_weighting(options.weighting);
        const LocalPredictor pred(mesh, fm, wt);
        // Per mesh marker, its gaps with the local deformation at both ends.
        std::vector<int> mesh_of(nm, -1);
        for (std::size_t i = 0; i < mm; ++i) mesh_of[cols[i]] = static_cast<int>(i);
        std::vector<std::vector<BlendGap>> blend(mm);
        std::vector<double> pos;
        auto deformation_at = [&](std::size_t f, int i, Eigen::Vector3d* d) {
            gather_frame(take, cols, f, pos);
            Eigen::Vector3d p;
            if (pred.predict(i, pos.data(), &p) < options.min_neighbors) return false;
            *d = Eigen::Map<const Eigen::Vector3d>(pos.data() + 3 * i) - p;
            return true;
        };
        const std::size_t window = std::max<std::size_t>(
                1, static_cast<std::size_t>(std::lround(options.blend_window_s * take.rate())));
        // Mean d over the captured run next to a gap end, walking away from it.
        auto end_deformation = [&](std::size_t start, int step, int i, Eigen::Vector3d* d) {
            Eigen::Vector3d sum = Eigen::Vector3d::Zero(), one;
            std::size_t n = 0;
            for (std::size_t k = 0; k < window; ++k) {
                const long f = static_cast<long>(start) + step * static_cast<long>(k);
                if (f < 0 || f >= static_cast<long>(nf) || !take.present(f, cols[i])) break;
                if (deformation_at(static_cast<std::size_t>(f), i, &one)) sum += one, ++n;
            }
            if (n == 0) return false;
            *d = sum / static_cast<double>(n);
            return true;
        };
        for (const Gap& g : gaps) {
            const int i = mesh_of[g.marker];
            if (i < 0) continue;
            BlendGap b;
            b.first = g.first;
            b.end = g.first + g.length;
            if (method == "local") {
                if (g.first > 0) b.has0 = end_deformation(g.first - 1, -1, i, &b.d0);
                if (b.end < nf) b.has1 = end_deformation(b.end, +1, i, &b.d1);
            }
            blend[i].push_back(b);
        }
        std::vector<std::size_t> cursor(mm, 0);
        std::vector<int> candidates;
        for (std::size_t f = 0; f < nf; ++f) {
            ticker.tick(f);
            gather_frame(take, cols, f, pos);
            candidates.clear();
            for (std::size_t i = 0; i < mm; ++i)
                if (!finite3(pos.data() + 3 * i) && !blocked[f * nm + cols[i]])
                    candidates.push_back(static_cast<int>(i));
            // Greedy (§4.3): the marker with the most present neighbors first;
            // once filled it serves as a neighbor of the others.
            while (!candidates.empty()) {
                std::size_t best = 0;
                int best_count = -1;
                for (std::size_t k = 0; k < candidates.size(); ++k) {
                    const int c = pred.present_neighbors(candidates[k], pos.data());
                    if (c > best_count) best_count = c, best = k;
                }
                if (best_count < options.min_neighbors) break;
                const int i = candidates[best];
                candidates.erase(candidates.begin() + static_cast<std::ptrdiff_t>(best));
                Eigen::Vector3d p;
                if (pred.predict(i, pos.data(), &p) < options.min_neighbors) continue;
                std::vector<BlendGap>& bl = blend[i];
                while (cursor[i] < bl.size() && bl[cursor[i]].end <= f) ++cursor[i];
                if (cursor[i] < bl.size() && bl[cursor[i]].first <= f) p += bl[cursor[i]].offset(f);
                for (int c = 0; c < 3; ++c) pos[3 * i + c] = p(c);
                out.at(f, cols[i]) = p;
                out.flags()[f * nm + cols[i]] = kFilled;
            }
        }
    }
    // Report what was filled and what is left, with reasons.
    report.filled_per_marker.assign(nm, 0);
    for (std::size_t f = 0; f < nf; ++f)
        for (std::size_t m = 0; m < nm; ++m)
            if (!take.present(f, m) && out.present(f, m)) ++report.filled_per_marker[m], ++report.filled;
    const bool temporal = method == "linear" || method == "spline";
    for (std::size_t m = 0; m < nm; ++m) {
        for (const Gap& g : find_gaps(out, m)) {
            UnfilledGap u;
            u.marker = take.names()[m];
            u.first = g.first;
            u.length = g.length;
            if (blocked[g.first * nm + m])
                u.reason = "longer than max_gap (" + std::to_string(limit) + " frames)";
            else if (temporal)
                u.reason = "touches the start or end of the take (no sample on one side)";
            else if (!in_mesh[m])
                u.reason = "marker is not in the marker mesh";
            else
                u.reason = "no usable neighbors (fewer than " + std::to_string(options.min_neighbors) +
                           " present)";
            report.still_missing += g.length;
            report.unfilled.push_back(u);
        }
    }
    return result;
}

}  // namespace facecap_pcl
