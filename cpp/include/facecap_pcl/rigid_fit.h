// SPDX-License-Identifier: MIT
// facecap_pcl: rigid and similarity fits of point sets, each set #N by 3 (one point a row).
#pragma once

#include <Eigen/Core>

#include "facecap_pcl/take.h"

namespace facecap_pcl {

/// x -> rotation * x + translation.
struct RigidTransform {
    Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
    Eigen::Vector3d translation = Eigen::Vector3d::Zero();
    Eigen::Vector3d apply(const Eigen::Vector3d& x) const { return rotation * x + translation; }
};

/// x -> scale * rotation * x + translation.
struct SimilarityTransform {
    double scale = 1.0;
    Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
    Eigen::Vector3d translation = Eigen::Vector3d::Zero();
    Eigen::Vector3d apply(const Eigen::Vector3d& x) const { return scale * (rotation * x) + translation; }
};

/// The rotation R minimizing sum |b_k - R a_k|^2, from h = sum a_k b_k^T
/// (Kabsch / Horn; by the quaternion characteristic polynomial, Theobald
/// 2005, with a closed-form eigen solve for nearly collinear sets).
/// \return false for a collinear set (s2 <= 1e-9 s1), where R is not unique.
///
/// The stages run the same solve, bit for bit, through private fast paths
/// (src/detail/rotations.h): detail::fit_rotations fits four cross-covariances
/// side by side in SIMD lanes, and detail::fit_rigid_pairs is fit_rigid over
/// point pairs read in place. Both live beside the QCP kernel, which the
/// local-frame predictions inline.
bool fit_rotation(const Eigen::Matrix3d& h, Eigen::Matrix3d* rotation);

/// The rigid motion (R, t) minimizing sum |dst_k - (R src_k + t)|^2 over the
/// rows of src and dst (Horn / Umeyama without scaling, solved by
/// fit_rotation about the centroids). \return false for fewer than 3
/// points, sets of different sizes, a collinear set or non-finite input.
bool fit_rigid(const Eigen::Ref<const RowMatrixX3d>& src, const Eigen::Ref<const RowMatrixX3d>& dst,
               Eigen::Matrix3d* rotation, Eigen::Vector3d* translation);

/// Horn's closed-form absolute orientation with unit quaternions (JOSA A
/// 4(4), 1987): the rotation and translation minimizing
/// sum_k w_k |R src_k + t - dst_k|^2. `weights` (#N) may be empty. Unlike
/// fit_rigid it takes weights and throws where that returns false; the face
/// deformation's fits use it.
/// \throws std::invalid_argument for mismatched sizes, fewer than 3 points
///         or non-positive total weight.
RigidTransform horn_fit(const Eigen::Ref<const RowMatrixX3d>& src, const Eigen::Ref<const RowMatrixX3d>& dst,
                        const Eigen::VectorXd& weights = Eigen::VectorXd());

/// Horn 1987 with scale: the similarity minimizing sum |s R src + t - dst|^2
/// (horn_fit's rotation, then the scale and translation in closed form).
/// \throws std::invalid_argument for fewer than 3 points, mismatched sizes,
///         or coincident or mirrored points.
SimilarityTransform similarity_fit(const Eigen::Ref<const RowMatrixX3d>& src,
                                   const Eigen::Ref<const RowMatrixX3d>& dst);

}  // namespace facecap_pcl
