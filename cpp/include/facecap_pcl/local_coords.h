// SPDX-License-Identifier: MIT
// facecap_pcl: local frames, local coordinates and neighbor predictions
// (Park 2010 §4.1-4.2, Eqs. 1-3).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "facecap_pcl/marker_mesh.h"
#include "facecap_pcl/rigid_fit.h"  // fit_rotation, fit_rigid
#include "facecap_pcl/take.h"

namespace facecap_pcl {

namespace detail {
struct PredictorBatches;
}  // namespace detail

/// How the frame of a marker is built from its present neighbors.
enum class FrameMethod {
    /// Least-squares rotation (Kabsch/Horn) of the neighborhood's reference
    /// offsets onto the present ones: robust under deformation.
    kFit,
    /// Park 2010 / Lipman et al. 2005: the mean normal of the triangles
    /// around the marker plus the direction to one fixed neighbor.
    kLipman,
};

/// How Eq. 3 combines the neighbors' estimates.
enum class NeighborWeighting {
    kUniform,  ///< the paper's plain mean
    /// Each estimate weighted by 1 / (floor^2 + the mean squared residual of
    /// its neighborhood fit): a neighbor whose own neighborhood deforms (so
    /// that its frame is uncertain) counts less. "fit" frames only.
    kResidual,
};

/// "fit" or "lipman". \throws std::invalid_argument otherwise.
FrameMethod parse_frame_method(const std::string& name);
std::string to_string(FrameMethod method);
/// The names parse_frame_method accepts, in FrameMethod's order.
const std::vector<std::string>& frame_method_names();
/// "uniform" or "residual". \throws std::invalid_argument otherwise.
NeighborWeighting parse_weighting(const std::string& name);
std::string to_string(NeighborWeighting weighting);
/// The names parse_weighting accepts, in NeighborWeighting's order.
const std::vector<std::string>& weighting_names();

/// Predicts markers from their present neighbors.
///
/// Positions passed in are #M by 3 in the mesh's marker order, NaN where
/// missing. Each frame is built from the neighbors present at that frame,
/// and its reference frame from exactly the same subset in the reference
/// pose, so that a missing neighbor does not bias the prediction.
class LocalPredictor {
public:
    /// `residual_floor` is the floor of kResidual weights, as a fraction of
    /// the mesh's mean edge length (0.03: about 1 mm on a face).
    explicit LocalPredictor(const MarkerMesh& mesh, FrameMethod method = FrameMethod::kFit,
                            NeighborWeighting weighting = NeighborWeighting::kUniform, double residual_floor = 0.03);

    const MarkerMesh& mesh() const { return *mesh_; }
    FrameMethod method() const { return method_; }
    NeighborWeighting weighting() const { return weighting_; }

    /// The rotation R taking marker j's reference neighborhood to its present
    /// one, built from j's neighbors present in `positions` other than
    /// `exclude_a` and `exclude_b`: current offset ~= R * reference offset.
    /// \return false when fewer than two usable, non-collinear neighbors.
    bool relative_rotation(int j, const double* positions, Eigen::Matrix3d* rotation, int exclude_a = -1,
                           int exclude_b = -1) const;

    /// Eq. 2: neighbor j's estimate of marker i. With "lipman" frames it is
    /// the paper's p_j + R (q_i - q_j); with "fit" frames the rotation is
    /// fitted about the centroid c of j and its usable neighbors, giving
    /// c_p + R (q_i - c_q), which no single marker's own motion dominates.
    /// `residual` (optional) receives the fit's mean squared residual.
    bool predict_from(int j, int i, const double* positions, Eigen::Vector3d* out, int exclude = -1,
                      double* residual = nullptr) const;

    /// Eq. 3: the (weighted) mean of the estimates of marker i from its
    /// present neighbors (i's own position is never used). `exclude` is one
    /// more marker to ignore. \return how many neighbors contributed (0: none).
    int predict(int i, const double* positions, Eigen::Vector3d* out, int exclude = -1) const;

    /// The rotations of the fits predict(i, ...) made, per neighbor of i.
    struct NeighborFits {
        std::vector<Eigen::Matrix3d> rotation;  ///< of neighbor mesh().neighbors(i)[q], where ok[q]
        std::vector<std::uint8_t> ok;
    };
    /// predict(i, positions, out), keeping in `fits` the rotation each
    /// neighbor j's fit gave: relative_rotation(j, positions, &r, i) bit for
    /// bit where that succeeds, and ok false where it fails. For estimators
    /// that rotate the same neighborhoods (LocalPca). "fit" frames; with
    /// "lipman" frames every ok is false.
    int predict(int i, const double* positions, Eigen::Vector3d* out, NeighborFits* fits) const;

    /// predict(i, positions) for every marker i at once (those with want[i]
    /// set; all when `want` is null): `out` (#M by 3) gets the estimates, NaN
    /// where none, `counts` (#M) how many neighbors contributed. Each
    /// neighborhood's sums are gathered once, and the fits without one marker
    /// come from them by a downdate: equal to predict to about 1e-9, and
    /// faster. With `target_in_frames`, neighbor j's rotation
    /// is fitted with the target i among j's neighbors (as in the paper's
    /// frames; only the centroids leave i out): one fit per neighborhood and
    /// frame. "fit" frames only; "lipman" always leaves the target out.
    void predict_all(const double* positions, double* out, int* counts, const std::uint8_t* want = nullptr,
                     bool target_in_frames = false) const;

    /// Number of i's neighbors present in `positions`.
    int present_neighbors(int i, const double* positions) const;

private:
    // The batched predictions (several estimates, or up to four frames in
    // SIMD lanes) serve the stages through detail::PredictorBatches
    // (src/detail/frame_batch.h), which documents them.
    friend struct detail::PredictorBatches;
    void predict_many(std::size_t n, const int* targets, const double* const* positions, Eigen::Vector3d* out,
                      int* counts, int exclude) const;
    void predict_all(std::size_t n, const double* const* positions, double* const* out, int* const* counts,
                     const std::uint8_t* const* want, bool target_in_frames) const;
    void predict_all_both(std::size_t n, const double* const* positions, double* const* out, int* const* counts,
                          double* const* out_in, int* const* counts_in, const std::uint8_t* const* want) const;

    bool lipman_frame(int j, const std::vector<int>& subset, const double* positions, bool reference,
                      Eigen::Matrix3d* frame) const;

    // predict for "fit" frames, from the flat arrays below.
    int predict_fit(int i, const double* positions, Eigen::Vector3d* out, int exclude) const;
    // predict_many for "fit" frames.
    void predict_fits(std::size_t n, const int* targets, const double* const* positions, Eigen::Vector3d* out,
                      int* counts, int exclude, NeighborFits* fits = nullptr) const;
    // predict_all with the target in the frames, from the flat arrays below.
    void predict_all_in_frames(const double* positions, double* out, int* counts, const std::uint8_t* want) const;
    // predict_all for n <= 4 frames (and, with out_in, predict_all_both).
    void predict_lanes(std::size_t n, const double* const* positions, double* const* out, int* const* counts,
                       const std::uint8_t* const* want, bool target_in_frames, double* const* out_in,
                       int* const* counts_in) const;

    const MarkerMesh* mesh_;
    FrameMethod method_;
    NeighborWeighting weighting_;
    double floor2_;  // squared residual floor, in squared take units
    // The neighbor lists in one array (marker j's are first_[j] to
    // first_[j + 1]), with the reference offsets q_k - q_j beside them.
    std::vector<int> first_, flat_;
    std::vector<double> offsets_;
    // Where each marker is a neighbor: marker i's entries are
    // into_first_[i] to into_first_[i + 1], each the index into flat_ of an
    // entry i (at first_[j] + t), in ascending j, and that j.
    std::vector<int> into_first_, into_flat_, into_j_;
};

/// Local coordinates of every mesh edge at every frame (Eq. 1):
/// `p~_ij^f = R_i^f (p_j^f - p_i^f)` for each directed edge (i, j), with the
/// frame of i built from all of its present neighbors. Coordinates are
/// expressed in the axes of the reference pose (R_i^f = R_rel^T, the inverse
/// of the relative rotation), so the reference local coordinates are the
/// reference offsets; for "lipman" this is the paper's Lipman-frame
/// coordinate rotated by the fixed reference frame. NaN where the frame of i
/// or marker j is missing.
struct LocalCoordinates {
    std::vector<std::pair<int, int>> edges;  ///< directed (i, j), mesh order
    std::vector<double> values;              ///< #F by #E by 3
};

/// \throws std::invalid_argument when the mesh names a marker the take lacks.
LocalCoordinates local_coordinates(const Take& take, const MarkerMesh& mesh, FrameMethod method = FrameMethod::kFit);

}  // namespace facecap_pcl
