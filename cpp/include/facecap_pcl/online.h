// SPDX-License-Identifier: MIT
// facecap_pcl: frame-by-frame cleaning for live capture (label, fill and
// denoise in local coordinates, with a fixed look-ahead).
#pragma once

#include <cstdint>
#include <deque>
#include <optional>
#include <string>
#include <vector>

#include "facecap_pcl/local_coords.h"
#include "facecap_pcl/marker_mesh.h"
#include "facecap_pcl/take.h"

namespace facecap_pcl {

struct OnlineOptions {
    /// Frames of look-ahead: a frame comes out this many pushes after it went
    /// in (the latency). 0: fully causal.
    int lookahead = 6;
    /// Past frames in the noise filter's window ([t - history, t + lookahead]).
    int history = 6;
    bool label = true;
    bool fill = true;
    bool denoise = true;
    /// An unlabeled point joins a missing marker when it lies within this
    /// many mean edge lengths of the marker's prediction from its neighbors.
    double label_radius = 0.5;
    std::string frame_method = "fit";  ///< "fit" or "lipman" (see local_coords.h)
};

/// One cleaned frame.
struct OnlineFrame {
    long index = 0;                   ///< 0-based count of pushed frames
    std::vector<double> positions;    ///< #M by 3, NaN where still missing
    std::vector<std::uint8_t> flags;  ///< #M: kCaptured | kLabeled | kFilled | kFiltered
};

/// Cleans a live capture one frame at a time. Each push labels the frame's
/// unlabeled points to its missing markers (nearest to the neighbors'
/// prediction, greedily, KdTreeFLANN candidates), fills what is still
/// missing with that prediction plus the marker's last local deformation
/// (d = p - p^ in the head's axes, carried across the gap), and queues the
/// frame. The frame `lookahead` pushes back is then denoised and returned:
/// its markers, expressed in the head's frame (the rigid fit of every
/// present marker), are averaged over the window [t - history,
/// t + lookahead] with Gaussian weights, so that the head's rigid motion
/// passes unfiltered. (One pass, unlike the offline denoiser's rounds, whose
/// neighbor predictions are too noisy to filter against in a single pass.)
class OnlineCleaner {
public:
    /// The marker mesh and reference pose come from `reference_take` (its
    /// first complete frame), or from `mesh` when given.
    /// \throws std::invalid_argument for negative lookahead or history, or a
    ///         non-positive label radius.
    explicit OnlineCleaner(const Take& reference_take, const OnlineOptions& options = {},
                           const MarkerMesh* mesh = nullptr);

    /// Pushes one frame: `labeled` is #M by 3 in the reference take's marker
    /// order (NaN where missing), `unlabeled` #U by 3. Returns the cleaned
    /// frame that is due, or nothing while the look-ahead fills.
    /// \throws std::invalid_argument, leaving the cleaner unchanged, for a
    ///         coordinate beyond kMaxCoordinateMm (see check_coordinates).
    std::optional<OnlineFrame> push(const double* labeled, const double* unlabeled = nullptr,
                                    std::size_t num_unlabeled = 0);
    /// The frames still held back (at the end of a capture).
    std::vector<OnlineFrame> flush();

    std::size_t num_markers() const { return names_.size(); }
    const std::vector<std::string>& names() const { return names_; }
    const MarkerMesh& mesh() const { return mesh_; }
    const OnlineOptions& options() const { return options_; }
    /// The last frame returned by push or flush (none yet: index -1).
    const OnlineFrame& last() const { return last_; }

private:
    struct Pending {
        long index;
        std::vector<double> p;  // labeled + filled, #M x 3 (mesh order)
        std::vector<double> s;  // p in the head's frame, #M x 3 (NaN: missing)
        Eigen::Matrix3d head = Eigen::Matrix3d::Identity();
        Eigen::Vector3d head_t = Eigen::Vector3d::Zero();
        std::vector<std::uint8_t> flags;
    };
    OnlineFrame emit(std::size_t slot);

    std::vector<std::string> names_;
    std::string units_;  // of the reference take, for the coordinate range check
    MarkerMesh mesh_;
    LocalPredictor predictor_;
    OnlineOptions options_;
    std::vector<int> to_mesh_;  // take marker -> mesh index
    std::deque<Pending> window_;
    long pushed_ = 0, emitted_ = 0;
    std::vector<double> weights_;  // filter weights over [-history, lookahead]
    OnlineFrame last_{-1, {}, {}};
    std::vector<double> held_;  // each marker's latest local deformation, head axes
    // The previous frame before its fill: positions (mesh order), head
    // rotation, and which markers were captured or labeled.
    std::vector<double> prev_p_;
    Eigen::Matrix3d prev_head_ = Eigen::Matrix3d::Identity();
    std::vector<std::uint8_t> prev_seen_;
};

}  // namespace facecap_pcl
