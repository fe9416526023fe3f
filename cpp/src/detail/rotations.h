// SPDX-License-Identifier: MIT
// facecap_pcl (private): the fast paths of rigid_fit.h: rotation fits in batches, rigid fits of pairs in place.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>

namespace facecap_pcl {
namespace detail {

/// The rotation fits of n cross-covariances h[k] (sum of reference offset
/// times current offset^T, as fit_rotation in facecap_pcl/rigid_fit.h takes), each from the bound
/// bound[k] that suits QCP ((sum |a|^2 + sum |b|^2) / 2; 0: none). r[k] and
/// ok[k] are what fit_rotation's QCP gives for h[k] and bound[k], bit for
/// bit; four fits run side by side, in AVX2 registers where the processor
/// has them (chosen at run time).
void fit_rotations(std::size_t n, const Eigen::Matrix3d* h, const double* bound, Eigen::Matrix3d* r, std::uint8_t* ok);

/// fit_rigid (facecap_pcl/rigid_fit.h) for the n point pairs src(k) -> dst(k)
/// (k < n; finite), without copying them into a #N by 3 set: the rotation and
/// translation taking the src points onto the dst points in the least-squares
/// sense. For the stages' fits of points they read in place (a frame's
/// markers, a model's mean pose).
template <class Src, class Dst>
bool fit_rigid_pairs(std::size_t n, const Src& src, const Dst& dst, Eigen::Matrix3d* r, Eigen::Vector3d* t) {
    if (n < 3) return false;
    Eigen::Vector3d cs = Eigen::Vector3d::Zero(), cd = Eigen::Vector3d::Zero();
    for (std::size_t k = 0; k < n; ++k) cs += src(k), cd += dst(k);
    cs /= static_cast<double>(n);
    cd /= static_cast<double>(n);
    Eigen::Matrix3d h = Eigen::Matrix3d::Zero();
    double g = 0.0;
    for (std::size_t k = 0; k < n; ++k) {
        const Eigen::Vector3d a = src(k) - cs, b = dst(k) - cd;
        h.noalias() += a * b.transpose();
        g += a.squaredNorm() + b.squaredNorm();
    }
    const double bound = 0.5 * g;
    std::uint8_t ok = 0;
    fit_rotations(1, &h, &bound, r, &ok);
    if (!ok) return false;
    *t = cd - *r * cs;
    return true;
}

}  // namespace detail
}  // namespace facecap_pcl
