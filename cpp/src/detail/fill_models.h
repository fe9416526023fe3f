// SPDX-License-Identifier: MIT
// facecap_pcl (private): the gap-fill models beside the local estimate:
// PCA on local coordinates (Park & Hodgins 2006, our reconstruction), Vicon's
// pattern and rigid-body fills, and Gløersen & Federolf 2016's PCA.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "facecap_pcl/local_coords.h"
#include "facecap_pcl/marker_mesh.h"
#include "facecap_pcl/take.h"

namespace facecap_pcl {
namespace detail {

/// Per marker j, PCA of its neighborhood's local coordinates
/// z_j = [R^T (p_k - p_j)]_{k in N_j}, learned from the frames of the take
/// where j and all its neighbors are present (METHOD-PH2006 §1.2).
class LocalPca {
public:
    /// `columns` maps mesh markers to take columns; the per-marker models are
    /// built on `threads` threads. `variance` is the share of variance the
    /// kept components reach (0.95).
    LocalPca(const Take& take, const std::vector<int>& columns, const LocalPredictor& predictor, int threads = 1,
             double variance = 0.95, std::size_t max_training_frames = 4000);

    /// Neighbor j's estimate of missing marker i: fit the components to the
    /// observed local coordinates of j's other present neighbors (ridge,
    /// lambda = 1e-3 sigma_1^2), rebuild i's. False when j has no model
    /// (too few training frames) or no frame at `positions`.
    /// `rotation` (optional): j's relative_rotation(j, positions, &r, i,
    /// exclude), where the caller has it already.
    bool predict_from(int j, int i, const double* positions, Eigen::Vector3d* out, int exclude = -1,
                      const Eigen::Matrix3d* rotation = nullptr) const;

    /// The mean of predict_from over i's present neighbors (Eq. 3 with PCA).
    /// `fits` (optional): the rotations of LocalPredictor::predict(i,
    /// positions, ..., fits), the neighborhoods' own, which are not fitted again.
    int predict(int i, const double* positions, Eigen::Vector3d* out,
                const LocalPredictor::NeighborFits* fits = nullptr) const;

    struct Model {
        bool ok = false;
        Eigen::VectorXd mean;   // 3 |N_j|
        Eigen::MatrixXd basis;  // 3 |N_j| by K
        double lambda = 0.0;
    };
    /// Marker j's model (for tests).
    const Model& model(int j) const { return models_[static_cast<std::size_t>(j)]; }

private:
    const LocalPredictor* pred_;
    std::vector<Model> models_;
    // Tells this model's factorizations apart in the per-thread cache of
    // predict_from (a later model may live at the same address).
    std::uint64_t id_;
};

/// PCA over the whole marker set, learned from the take's complete frames
/// (Gløersen & Federolf 2016, weighted variant R2): for each marker i the
/// columns are weighted by exp(-d^2 / (2 s^2)), d the distance to i in the
/// mean pose and s = 2 x the mesh's mean edge length, and i is rebuilt from
/// the components fitted to the present markers, in the coordinates of
/// `GlobalPcaFrame`.
enum class GlobalPcaFrame {
    /// Every frame first brought to the mean pose by a rigid fit of its
    /// present markers, so that the components model expression, not head
    /// motion (the pose in the reference pose's principal axes).
    kHead,
    /// The frames as they are, in the reference pose's principal axes: a
    /// rigid motion of the whole take moves the estimates with it.
    kPrincipalAxes,
    /// The lab's coordinates, each standardized on its own (the paper).
    kLab,
};

class GlobalPca {
public:
    /// The per-marker bases are built on `threads` threads.
    GlobalPca(const Take& take, const std::vector<int>& columns, const MarkerMesh& mesh, GlobalPcaFrame frame,
              int threads = 1, double variance = 0.99, std::size_t max_training_frames = 4000);
    bool ok() const { return ok_; }
    /// Marker i from the present markers of `positions` (#M by 3, mesh order).
    bool predict(int i, const double* positions, Eigen::Vector3d* out) const;

    /// The model (for tests): marker i's basis (K by 3M, transposed) and
    /// column weights, the coordinates' means and standard deviations (in
    /// the reference pose's principal axes), the pose every frame is brought
    /// to in the head's frame.
    const Eigen::MatrixXd& basis(int i) const { return basis_[static_cast<std::size_t>(i)]; }
    const Eigen::RowVectorXd& weight(int i) const { return weight_[static_cast<std::size_t>(i)]; }
    const Eigen::RowVectorXd& mean() const { return mean_; }
    const Eigen::RowVectorXd& scale() const { return sd_; }
    const Eigen::Matrix3Xd& mean_pose() const { return mean_pose_; }
    /// x -> R x + t into the coordinates of a model that is not in the head's
    /// frame (the identity in the lab's).
    const Eigen::Matrix3d& frame_rotation() const { return frame_rot_; }
    const Eigen::Vector3d& frame_translation() const { return frame_tr_; }

private:
    bool ok_ = false;
    bool stabilize_;
    Eigen::RowVectorXd mean_, sd_;
    Eigen::Matrix3Xd mean_pose_;
    // Into the reference pose's principal axes: the frame the plain model's
    // coordinates are taken in (the stabilized model's pose lies in it too).
    Eigen::Matrix3d frame_rot_ = Eigen::Matrix3d::Identity();
    Eigen::Vector3d frame_tr_ = Eigen::Vector3d::Zero();
    std::vector<Eigen::MatrixXd> basis_;  // per marker: K by 3M (the basis, transposed)
    std::vector<Eigen::MatrixXd> proj_;   // per marker: 3M by 3M, basis_^T basis_
    std::vector<Eigen::RowVectorXd> weight_;
    std::vector<Eigen::RowVectorXd> col_scale_;  // per marker: weight_ / sd_
    // Tells this model's solutions apart in the per-thread cache of predict.
    std::uint64_t id_;
};

/// Per mesh marker i, the other mesh markers ranked by how well they carry
/// i across a gap, from the take's captured samples (at most `max_frames`
/// frames, evenly spaced; pairs seen together in fewer than 10 of them are
/// not ranked). Both spreads are of quantities a rigid motion of the whole
/// take leaves unchanged, so the ranking does not depend on the lab's frame;
/// ties go to the first name.
struct DonorRanking {
    /// By the spread of the offset p_i - p_k (the trace of its covariance):
    /// donors whose translation carries i (a pattern fill).
    std::vector<std::vector<int>> by_offset;
    /// By the spread of the distance |p_i - p_k|: donors rigidly attached to
    /// i (a rigid carry of several), wherever the mesh puts them.
    std::vector<std::vector<int>> by_distance;
};

/// The `keep` best donors of each marker of `columns` (mesh order), on
/// `threads` threads; `here` (#F x #M) says which samples were captured.
DonorRanking rank_donors(const Take& take, const std::vector<int>& columns, const MarkerMesh& mesh,
                         const std::vector<std::uint8_t>& here, std::size_t keep, int threads = 1,
                         std::size_t max_frames = 4000);

/// Vicon's pattern fill: F(t) = V(F)(t) - V(D)(t) + D(t), V the linear
/// interpolation across the gap, D the donor: the neighbor present over the
/// whole gap whose motion correlates best with the target's around it.
void fill_pattern(const Take& in, Take& out, const std::vector<int>& columns, const std::vector<Gap>& gaps,
                  const std::vector<bool>& blocked);

/// The rigid-body fill of Vicon / QTM: a rigid transform of 3+ neighbors
/// (present over the whole gap) carries the target from each gap end; the
/// two are blended linearly across the gap.
void fill_rigid(const Take& in, Take& out, const MarkerMesh& mesh, const std::vector<int>& columns,
                const std::vector<Gap>& gaps, const std::vector<bool>& blocked);

/// Gløersen & Federolf 2016 (PLoS ONE 11(3):e0152616), weighted variant R2
/// (GlobalPca in the lab's coordinates, as published), each missing sample
/// rebuilt from the captured markers of its frame.
void fill_gloersen(const Take& in, Take& out, const MarkerMesh& mesh, const std::vector<int>& columns,
                   const std::vector<std::uint8_t>& blocked_sample);

}  // namespace detail
}  // namespace facecap_pcl
