// SPDX-License-Identifier: MIT
// facecap_pcl: the rigid fit of row point sets, Horn's weighted fit and the similarity fit.
#include "facecap_pcl/rigid_fit.h"

#include <Eigen/Dense>
#include <Eigen/Eigenvalues>
#include <cstddef>
#include <stdexcept>

#include "detail/point_weights.h"
#include "detail/rotations.h"

namespace facecap_pcl {

// fit_rotation is defined beside the QCP kernel (local_coords.cpp), which the
// local-frame predictions inline; fit_rigid is the stages' fit of point pairs.
bool fit_rigid(const Eigen::Ref<const RowMatrixX3d>& src, const Eigen::Ref<const RowMatrixX3d>& dst,
               Eigen::Matrix3d* rotation, Eigen::Vector3d* translation) {
    if (src.rows() < 3 || src.rows() != dst.rows() || !src.allFinite() || !dst.allFinite()) return false;
    const auto row = [](const Eigen::Ref<const RowMatrixX3d>& p) {
        return [&p](std::size_t k) { return Eigen::Vector3d(p.row(static_cast<Eigen::Index>(k)).transpose()); };
    };
    return detail::fit_rigid_pairs(static_cast<std::size_t>(src.rows()), row(src), row(dst), rotation, translation);
}

RigidTransform horn_fit(const Eigen::Ref<const RowMatrixX3d>& src, const Eigen::Ref<const RowMatrixX3d>& dst,
                        const Eigen::VectorXd& weights) {
    if (src.rows() != dst.rows()) throw std::invalid_argument("horn_fit: src and dst differ in size");
    if (src.rows() < 3) throw std::invalid_argument("horn_fit needs at least 3 points");
    const Eigen::VectorXd w = detail::normalized_weights(weights, src.rows());
    const double ws = w.sum();
    const Eigen::RowVector3d cs = (w.transpose() * src) / ws, cd = (w.transpose() * dst) / ws;
    Eigen::Matrix3d m = Eigen::Matrix3d::Zero();
    for (Eigen::Index k = 0; k < src.rows(); ++k) m += w(k) * (src.row(k) - cs).transpose() * (dst.row(k) - cd);
    // Horn's symmetric 4x4 matrix; its top eigenvector is the unit quaternion.
    const double sxx = m(0, 0), sxy = m(0, 1), sxz = m(0, 2), syx = m(1, 0), syy = m(1, 1), syz = m(1, 2),
                 szx = m(2, 0), szy = m(2, 1), szz = m(2, 2);
    Eigen::Matrix4d n;
    // clang-format off: one row of Horn's N a line
    n << sxx + syy + szz, syz - szy, szx - sxz, sxy - syx,
         syz - szy, sxx - syy - szz, sxy + syx, szx + sxz,
         szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy,
         sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz;
    // clang-format on
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> eig(n);
    const Eigen::Vector4d q = eig.eigenvectors().col(3);
    RigidTransform out;
    out.rotation = Eigen::Quaterniond(q(0), q(1), q(2), q(3)).normalized().toRotationMatrix();
    out.translation = cd.transpose() - out.rotation * cs.transpose();
    return out;
}

SimilarityTransform similarity_fit(const Eigen::Ref<const RowMatrixX3d>& src,
                                   const Eigen::Ref<const RowMatrixX3d>& dst) {
    const RigidTransform r = horn_fit(src, dst);
    const Eigen::RowVector3d cs = src.colwise().mean(), cd = dst.colwise().mean();
    double num = 0.0, den = 0.0;
    for (Eigen::Index k = 0; k < src.rows(); ++k) {
        const Eigen::Vector3d a = (src.row(k) - cs).transpose(), b = (dst.row(k) - cd).transpose();
        num += b.dot(r.rotation * a);
        den += a.squaredNorm();
    }
    if (!(den > 0.0) || !(num > 0.0))
        throw std::invalid_argument("similarity_fit: the points are coincident or mirrored");
    SimilarityTransform s;
    s.rotation = r.rotation;
    s.scale = num / den;
    s.translation = cd.transpose() - s.scale * (r.rotation * cs.transpose());
    return s;
}

}  // namespace facecap_pcl
