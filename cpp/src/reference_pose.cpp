// SPDX-License-Identifier: MIT
// facecap_pcl: the reference (neutral) pose of a take whose frames each lack some markers.
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <numeric>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "detail/rotations.h"
#include "facecap_pcl/marker_mesh.h"

namespace facecap_pcl {
namespace {

// The robust pose looks at about this many frames of a long take, evenly
// spread, and at every frame of a marker that the spread would see too
// rarely: a pose needs typical samples, not all of them.
constexpr std::size_t kPoseFrames = 4000;
// Rounds of align-then-median: the first aligns on the frame with the most
// markers, the second on the first round's pose, which holds them all.
constexpr int kPoseRounds = 2;
constexpr int kWeiszfeldIterations = 50;

// Present frames per take column.
std::vector<std::size_t> present_counts(const Take& take) {
    std::vector<std::size_t> count(take.num_markers(), 0);
    for (std::size_t f = 0; f < take.num_frames(); ++f)
        for (std::size_t m = 0; m < take.num_markers(); ++m) count[m] += take.present(f, m);
    return count;
}

std::string too_rare_reason(std::size_t present, std::size_t min_present) {
    if (present == 0) return "never present";
    return "present in only " + std::to_string(present) + " frame(s), fewer than min_present_frames (" +
           std::to_string(min_present) + ")";
}

// The geometric median of `points` (Weiszfeld), which, unlike a median per
// axis, does not depend on the axes the points are given in.
Eigen::Vector3d geometric_median(const std::vector<Eigen::Vector3d>& points) {
    Eigen::Vector3d x = Eigen::Vector3d::Zero();
    for (const Eigen::Vector3d& p : points) x += p;
    x /= static_cast<double>(points.size());
    for (int it = 0; it < kWeiszfeldIterations; ++it) {
        Eigen::Vector3d num = Eigen::Vector3d::Zero();
        double den = 0.0;
        for (const Eigen::Vector3d& p : points) {
            const double d = (p - x).norm();
            if (d < 1e-12) continue;  // a sample at the estimate: the step is defined without it
            num += p / d;
            den += 1.0 / d;
        }
        if (!(den > 0.0)) break;
        const Eigen::Vector3d next = num / den;
        const double step = (next - x).norm();
        x = next;
        if (step < 1e-12 * (1.0 + x.norm())) break;
    }
    return x;
}

// The frames the robust pose looks at: evenly spread, plus every frame of a
// marker the spread sees in fewer than `min_present` frames.
std::vector<std::size_t> pose_frames(const Take& take, const std::vector<int>& markers, int min_present) {
    const std::size_t nf = take.num_frames();
    const std::size_t stride = std::max<std::size_t>(1, (nf + kPoseFrames - 1) / kPoseFrames);
    std::vector<std::uint8_t> chosen(nf, 0);
    for (std::size_t f = 0; f < nf; f += stride) chosen[f] = 1;
    for (const int m : markers) {
        std::size_t seen = 0;
        for (std::size_t f = 0; f < nf; f += stride) seen += take.present(f, static_cast<std::size_t>(m));
        if (seen >= static_cast<std::size_t>(min_present)) continue;
        for (std::size_t f = 0; f < nf; ++f)
            if (take.present(f, static_cast<std::size_t>(m))) chosen[f] = 1;
    }
    std::vector<std::size_t> frames;
    for (std::size_t f = 0; f < nf; ++f)
        if (chosen[f]) frames.push_back(f);
    return frames;
}

// The frame of `frames` with the most of `markers` present (the first of them).
std::size_t fullest_frame(const Take& take, const std::vector<std::size_t>& frames, const std::vector<int>& markers) {
    std::size_t best = frames.front(), best_count = 0;
    for (const std::size_t f : frames) {
        std::size_t c = 0;
        for (const int m : markers) c += take.present(f, static_cast<std::size_t>(m));
        if (c > best_count) best = f, best_count = c;
    }
    return best;
}

// A pose over `markers` (rows in their order), and which rows it has.
struct PartialPose {
    RowMatrixX3d positions;
    std::vector<std::uint8_t> placed;
};

// The rigid motion (rot, tr) taking frame f's samples onto `pose`, fitted on
// the markers both have; false with fewer than 3 of them.
bool fit_frame_to_pose(const Take& take, std::size_t f, const std::vector<int>& markers, const PartialPose& pose,
                       Eigen::Matrix3d* rot, Eigen::Vector3d* tr) {
    std::vector<int> shared;
    for (std::size_t r = 0; r < markers.size(); ++r)
        if (pose.placed[r] && take.present(f, static_cast<std::size_t>(markers[r])))
            shared.push_back(static_cast<int>(r));
    return detail::fit_rigid_pairs(
            shared.size(),
            [&](std::size_t k) {
                return Eigen::Vector3d(
                        take.at(f, static_cast<std::size_t>(markers[static_cast<std::size_t>(shared[k])])));
            },
            [&](std::size_t k) { return Eigen::Vector3d(pose.positions.row(shared[k]).transpose()); }, rot, tr);
}

// Frame f rigidly aligned onto `pose`: the aligned samples of every marker
// present at f are appended to samples[row].
void align_frame(const Take& take, std::size_t f, const std::vector<int>& markers, const PartialPose& pose,
                 std::vector<std::vector<Eigen::Vector3d>>& samples) {
    Eigen::Matrix3d rot;
    Eigen::Vector3d tr;
    if (!fit_frame_to_pose(take, f, markers, pose, &rot, &tr)) return;
    for (std::size_t r = 0; r < markers.size(); ++r)
        if (take.present(f, static_cast<std::size_t>(markers[r])))
            samples[r].push_back(rot * Eigen::Vector3d(take.at(f, static_cast<std::size_t>(markers[r]))) + tr);
}

// The robust pose over `markers` (take columns): see reference_pose.
PartialPose robust_pose(const Take& take, const std::vector<int>& markers, int min_present) {
    const std::vector<std::size_t> frames = pose_frames(take, markers, min_present);
    const std::size_t base = fullest_frame(take, frames, markers);
    PartialPose pose{RowMatrixX3d::Zero(static_cast<Eigen::Index>(markers.size()), 3),
                     std::vector<std::uint8_t>(markers.size(), 0)};
    for (std::size_t r = 0; r < markers.size(); ++r)
        if (take.present(base, static_cast<std::size_t>(markers[r]))) {
            pose.positions.row(static_cast<Eigen::Index>(r)) =
                    take.at(base, static_cast<std::size_t>(markers[r])).transpose();
            pose.placed[r] = 1;
        }
    for (int round = 0; round < kPoseRounds; ++round) {
        std::vector<std::vector<Eigen::Vector3d>> samples(markers.size());
        for (const std::size_t f : frames) align_frame(take, f, markers, pose, samples);
        PartialPose next{RowMatrixX3d::Zero(pose.positions.rows(), 3), std::vector<std::uint8_t>(markers.size(), 0)};
        for (std::size_t r = 0; r < markers.size(); ++r) {
            if (samples[r].empty()) continue;
            next.positions.row(static_cast<Eigen::Index>(r)) = geometric_median(samples[r]).transpose();
            next.placed[r] = 1;
        }
        pose = std::move(next);
    }
    return pose;
}

// `pose` (over `markers`) rigidly aligned onto frame f's samples of them.
RowMatrixX3d aligned_to_frame(const Take& take, std::size_t f, const std::vector<int>& markers,
                              const PartialPose& pose) {
    Eigen::Matrix3d rot;
    Eigen::Vector3d tr;
    if (!fit_frame_to_pose(take, f, markers, pose, &rot, &tr))
        throw std::invalid_argument("reference frame " + std::to_string(f) +
                                    " has fewer than 3 of the markers "
                                    "that can be placed: the ones it lacks cannot be placed around them");
    // The inverse motion: from the pose onto the frame.
    RowMatrixX3d out(pose.positions.rows(), 3);
    for (Eigen::Index r = 0; r < out.rows(); ++r)
        out.row(r) = (rot.transpose() * (pose.positions.row(r).transpose() - tr)).transpose();
    return out;
}

void check_enough_placed(const ReferencePose& pose) {
    if (pose.names.size() >= 3) return;
    std::string list;
    for (std::size_t k = 0; k < pose.left_out.size() && k < 8; ++k)
        list += (k ? "; " : "") + pose.left_out[k].name + ": " + pose.left_out[k].reason;
    if (pose.left_out.size() > 8) list += "; ...";
    throw std::invalid_argument("a reference pose needs at least 3 markers that can be placed, the take has " +
                                std::to_string(pose.names.size()) + (list.empty() ? "" : " (left out: " + list + ")"));
}

bool complete_at(const Take& take, const std::vector<int>& markers, std::size_t f) {
    return std::all_of(markers.begin(), markers.end(),
                       [&](int m) { return take.present(f, static_cast<std::size_t>(m)); });
}

// Frame f's samples of `markers` (all present there) as the pose.
ReferencePose frame_pose(const Take& take, const std::vector<int>& markers, std::size_t f) {
    ReferencePose pose;
    pose.frame = static_cast<long>(f);
    pose.positions.resize(static_cast<Eigen::Index>(markers.size()), 3);
    for (std::size_t r = 0; r < markers.size(); ++r) {
        pose.names.push_back(take.names()[static_cast<std::size_t>(markers[r])]);
        pose.positions.row(static_cast<Eigen::Index>(r)) = take.at(f, static_cast<std::size_t>(markers[r])).transpose();
    }
    return pose;
}

}  // namespace

std::optional<std::size_t> first_complete_frame(const Take& take, const std::vector<int>& markers) {
    for (std::size_t f = 0; f < take.num_frames(); ++f)
        if (complete_at(take, markers, f)) return f;
    return std::nullopt;
}

ReferencePose reference_pose(const Take& take, std::optional<std::size_t> frame, const MarkerMeshOptions& options) {
    if (take.num_frames() == 0) throw std::invalid_argument("the take has no frames");
    if (frame && *frame >= take.num_frames())
        throw std::invalid_argument("reference frame " + std::to_string(*frame) + " is outside the take (" +
                                    std::to_string(take.num_frames()) + " frames)");
    // A frame with every marker is the pose, as it stands.
    std::vector<int> all(take.num_markers());
    std::iota(all.begin(), all.end(), 0);
    const std::optional<std::size_t> complete = frame ? frame : first_complete_frame(take, all);
    if (complete && complete_at(take, all, *complete)) {
        ReferencePose at_frame = frame_pose(take, all, *complete);
        check_enough_placed(at_frame);
        return at_frame;
    }
    const std::vector<std::size_t> count = present_counts(take);
    ReferencePose pose;
    std::vector<int> candidates;
    // A take shorter than min_present_frames asks for all its frames.
    const std::size_t needed =
            std::min(static_cast<std::size_t>(std::max(options.min_present_frames, 1)), take.num_frames());
    for (std::size_t m = 0; m < take.num_markers(); ++m) {
        // A marker of the given frame is placed there, however rare it is.
        if (count[m] >= needed || (frame && take.present(*frame, m)))
            candidates.push_back(static_cast<int>(m));
        else
            pose.left_out.push_back({take.names()[m], count[m], too_rare_reason(count[m], needed)});
    }
    std::optional<std::size_t> whole;
    if (!frame)
        whole = first_complete_frame(take, candidates);
    else if (complete_at(take, candidates, *frame))
        whole = frame;
    if (whole) {
        ReferencePose at_frame = frame_pose(take, candidates, *whole);
        at_frame.left_out = std::move(pose.left_out);
        check_enough_placed(at_frame);
        return at_frame;
    }
    PartialPose robust = robust_pose(take, candidates, options.min_present_frames);
    if (frame) {
        // The given frame's own samples, and the robust pose around them.
        RowMatrixX3d around = aligned_to_frame(take, *frame, candidates, robust);
        for (std::size_t r = 0; r < candidates.size(); ++r)
            if (take.present(*frame, static_cast<std::size_t>(candidates[r]))) {
                around.row(static_cast<Eigen::Index>(r)) =
                        take.at(*frame, static_cast<std::size_t>(candidates[r])).transpose();
                robust.placed[r] = 1;
            }
        robust.positions = std::move(around);
        pose.frame = static_cast<long>(*frame);
    }
    std::vector<Eigen::Index> rows;
    for (std::size_t r = 0; r < candidates.size(); ++r) {
        const std::size_t m = static_cast<std::size_t>(candidates[r]);
        if (robust.placed[r]) {
            pose.names.push_back(take.names()[m]);
            rows.push_back(static_cast<Eigen::Index>(r));
        } else {
            pose.left_out.push_back(
                    {take.names()[m], count[m], "never present in a frame with 3 other markers that can be placed"});
        }
    }
    std::sort(pose.left_out.begin(), pose.left_out.end(), [&](const LeftOutMarker& a, const LeftOutMarker& b) {
        return take.marker_index(a.name) < take.marker_index(b.name);
    });
    pose.positions.resize(static_cast<Eigen::Index>(rows.size()), 3);
    for (std::size_t k = 0; k < rows.size(); ++k)
        pose.positions.row(static_cast<Eigen::Index>(k)) = robust.positions.row(rows[k]);
    check_enough_placed(pose);
    return pose;
}

ReferencePose neutral_pose(const Take& neutral, const Take& take, const MarkerMeshOptions& options) {
    const ReferencePose own = reference_pose(neutral, std::nullopt, options);
    const double scale = millimetres_per_unit(neutral.units()) / millimetres_per_unit(take.units());
    ReferencePose pose;
    pose.frame = -1;
    std::vector<Eigen::Index> rows;
    for (std::size_t m = 0; m < take.num_markers(); ++m) {
        const std::string& name = take.names()[m];
        const auto at = std::find(own.names.begin(), own.names.end(), name);
        if (at != own.names.end()) {
            pose.names.push_back(name);
            rows.push_back(static_cast<Eigen::Index>(at - own.names.begin()));
            continue;
        }
        const auto out = std::find_if(own.left_out.begin(), own.left_out.end(),
                                      [&](const LeftOutMarker& l) { return l.name == name; });
        std::size_t present = 0;
        for (std::size_t f = 0; f < take.num_frames(); ++f) present += take.present(f, m);
        pose.left_out.push_back({name, present,
                                 out == own.left_out.end()
                                         ? "not in the neutral take"
                                         : "cannot be placed in the neutral take (" + out->reason + ")"});
    }
    pose.positions.resize(static_cast<Eigen::Index>(rows.size()), 3);
    for (std::size_t k = 0; k < rows.size(); ++k)
        pose.positions.row(static_cast<Eigen::Index>(k)) = scale * own.positions.row(rows[k]);
    check_enough_placed(pose);
    return pose;
}

}  // namespace facecap_pcl
