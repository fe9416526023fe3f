// SPDX-License-Identifier: MIT
// facecap_pcl: a detailed face mesh driven by cleaned markers, per region
// (Park 2010 §5, Park & Hodgins 2006 §3): rigid (Horn), then quadratic
// (Ceres), then a radial-basis residual, blended with smooth vertex weights.
#pragma once

#include <Eigen/Core>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "facecap_pcl/deformation.h"
#include "facecap_pcl/marker_mesh.h"
#include "facecap_pcl/progress.h"
#include "facecap_pcl/rigid_fit.h"  // SimilarityTransform, similarity_fit
#include "facecap_pcl/take.h"

namespace facecap_pcl {

/// Markers grouped into regions that move alike. A marker on a border may
/// belong to several regions with blend weights (each marker's weights are
/// normalized to sum to 1).
struct RegionMap {
    std::vector<std::string> regions;  ///< region names, in order
    /// marker name -> (region name -> weight)
    std::map<std::string, std::map<std::string, double>> weights;
    /// Markers whose rigid fit is the head's motion (vertices far from every
    /// marker follow it). Empty: every marker.
    std::vector<std::string> head_markers;

    /// One marker to one region, weight 1.
    void assign(const std::string& marker, const std::string& region, double weight = 1.0);
    /// The markers with a positive weight in `region`.
    std::vector<std::string> members(const std::string& region) const;
    /// \throws std::invalid_argument naming the region, marker or weight at
    ///         fault: an unknown region, a negative or non-finite weight, a
    ///         marker with no positive weight.
    void validate() const;
};

/// A point on the mesh surface: triangle `triangle`, barycentric weights.
struct SurfacePoint {
    int triangle = -1;
    Eigen::Vector3d barycentric = Eigen::Vector3d::Zero();
    Eigen::Vector3d position = Eigen::Vector3d::Zero();  ///< on the registered mesh
    double distance = 0.0;                               ///< marker to surface, take units
};

struct FaceModelOptions {
    /// The reference take frame; unset: the first frame where every marker
    /// of the model is present.
    std::optional<std::size_t> reference_frame;
    /// Warp the aligned mesh (RBF of the marker-to-surface offsets) so that
    /// each marker's surface point lies on the marker.
    bool warp_to_markers = true;
    /// A marker influences the vertices within this many times the median
    /// geodesic spacing of the markers (compactly supported Shepard weights).
    double support = 4.5;
    /// Vertices farther than fade_start (times the spacing) from every marker
    /// blend toward the rigid head motion, which they follow fully beyond
    /// fade_end. fade_end must not exceed support.
    double fade_start = 1.5;
    double fade_end = 4.0;
};

/// The deformation stages, applied in this order; DeformOptions::stages
/// names them.
enum class DeformStage {
    kRigid,      ///< "rigid": Horn's fit per region (always applied)
    kQuadratic,  ///< "quadratic": the Ceres quadratic fit of what the rigid leaves
    kRbf,        ///< "rbf": the radial-basis residual at the markers
};

/// The names DeformOptions::stages accepts, in DeformStage's order.
const std::vector<std::string>& deform_stage_names();
/// The stage named `name`. \throws std::invalid_argument naming them all.
DeformStage parse_deform_stage(const std::string& name);
std::string to_string(DeformStage stage);

struct DeformOptions {
    /// Any of "rigid", "quadratic", "rbf", applied in that order; "rigid" is
    /// always there.
    std::vector<std::string> stages = {"rigid", "quadratic", "rbf"};
    /// The quadratic fit; the pull toward the identity is 0.1 here: on the
    /// ICT expression ground truth the full model is as good from 0.01 to
    /// 0.3, and in leave-one-marker-out on the AnimFace takes 0.1 is where
    /// each stage improves on the one before (docs/deformation.md).
    QuadraticFitOptions quadratic = [] {
        QuadraticFitOptions o;
        o.regularization = 0.1;
        return o;
    }();
    bool warm_start = true;  ///< start each region's fit from the previous frame
    /// Markers left out of every fit (leave-one-out evaluation).
    std::vector<std::string> exclude_markers;
    /// Count triangles whose normal turns against the reference normal.
    bool count_flipped = true;
    /// A region's non-rigid part (quadratic and RBF) is evaluated at most
    /// this many region radii (largest marker distance from its centroid)
    /// from the centroid; farther vertices get the value at that radius
    /// instead of a growing extrapolation. 0 or less: no limit.
    double extrapolation_radius = 1.0;
    /// The RBF stage's kernel: with an affine term (when the region's
    /// markers allow it) or without, and its smoothing as a fraction of the
    /// region radius (0: exact interpolation of the marker residuals).
    /// A region fits its quadratic terms only with at least this many
    /// present markers, its linear (affine) terms with at least
    /// min_markers_affine, and is rigid below that (Park & Hodgins 2006:
    /// 9 and 4, so that no fit is under-determined).
    int min_markers_quadratic = 9;
    int min_markers_affine = 4;
    bool rbf_affine = false;
    double rbf_smoothing = 0.0;
};

/// One region's solver record over the take.
struct RegionReport {
    std::string name;
    std::vector<std::string> markers;
    std::vector<std::string> status;   ///< per frame: Ceres termination, "RIGID" or "FALLBACK"
    std::vector<int> iterations;       ///< per frame
    std::vector<double> final_cost;    ///< per frame (0 without the quadratic stage)
    std::vector<double> rms_residual;  ///< per frame, after the last stage's fit at the markers
    std::size_t fallback_frames = 0;   ///< frames with < 3 present markers: head motion used
    std::size_t not_converged = 0;     ///< frames whose Ceres status is not CONVERGENCE
    long worst_frame = -1;             ///< the frame of the largest rms_residual
    double max_rms_residual = 0.0, mean_rms_residual = 0.0, max_final_cost = 0.0;
    int max_iterations = 0;
};

struct DeformReport {
    std::vector<std::string> stages;
    std::vector<RegionReport> regions;
    std::vector<int> flipped_triangles;  ///< per frame
    std::size_t frames_with_flips = 0;
    std::size_t frames = 0;
    double seconds = 0.0;
    std::string summary() const;
};

/// The deformed mesh over a take, in the take's coordinates and units.
struct DeformResult {
    std::size_t num_frames = 0, num_vertices = 0;
    std::vector<float> vertices;  ///< #F by #V by 3
    std::vector<std::string> marker_names;
    std::vector<float> marker_surface;  ///< #F by #M by 3: each marker's bound surface point
    Triangles faces;
    double rate = 0.0;
    long first_frame = 0;
    std::string units;
    DeformReport report;
};

/// A detailed face mesh registered to the reference pose of a take and
/// driven region by region from marker positions.
class FaceModel {
public:
    /// Registers `vertices`/`faces` (any units: a similarity is fitted) to
    /// the reference pose of `reference_take`:
    ///  1. a similarity from `correspondences` (marker name -> vertex index,
    ///     at least 3),
    ///  2. each marker snapped to its closest surface point (KdTreeFLANN
    ///     candidates, exact point-triangle distance),
    ///  3. optionally a warp so that the mesh passes through the markers.
    /// Every marker of `regions` must be in the take.
    /// \throws std::invalid_argument naming the marker, vertex or region at fault.
    FaceModel(const Eigen::Ref<const RowMatrixX3d>& vertices, const Triangles& faces, const Take& reference_take,
              RegionMap regions, const std::map<std::string, int>& correspondences,
              const FaceModelOptions& options = {});

    /// Drives the mesh with the markers of `take` (same names; missing
    /// samples are left out of that frame's fits).
    DeformResult deform(const Take& take, const DeformOptions& options = {}, const ProgressFn& progress = {}) const;

    const RowMatrixX3d& reference_vertices() const { return vertices_; }  ///< registered, take space
    const Triangles& faces() const { return faces_; }
    const std::vector<std::string>& marker_names() const { return markers_; }
    const RowMatrixX3d& marker_reference() const { return reference_; }
    const std::vector<SurfacePoint>& surface_points() const { return bound_; }
    const RegionMap& regions() const { return regions_; }
    const SimilarityTransform& alignment() const { return alignment_; }
    long reference_frame() const { return reference_frame_; }
    /// #V by (#regions + 1): each vertex's region weights, the last column
    /// the rigid head's. Rows sum to 1.
    const Eigen::MatrixXd& vertex_weights() const { return vertex_weights_; }
    /// The median geodesic distance from a marker to its nearest marker.
    double marker_spacing() const { return spacing_; }

private:
    RowMatrixX3d vertices_;
    Triangles faces_;
    std::vector<std::string> markers_;
    RowMatrixX3d reference_;
    std::vector<SurfacePoint> bound_;
    RegionMap regions_;
    Eigen::MatrixXd marker_weights_;  ///< #M by #regions (alpha)
    std::vector<int> head_;           ///< marker indices of the head fit
    Eigen::MatrixXd vertex_weights_;  ///< #V by (#regions + 1) (beta)
    SimilarityTransform alignment_;
    long reference_frame_ = -1;
    double spacing_ = 0.0;
};

}  // namespace facecap_pcl
