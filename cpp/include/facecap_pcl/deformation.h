// SPDX-License-Identifier: MIT
// facecap_pcl: the building blocks of surface deformation (Park 2010 §5,
// Park & Hodgins 2006): a region's rigid motion (Horn 1987), its quadratic
// deformation refined with Ceres, and a radial-basis interpolant of what is left.
#pragma once

#include <Eigen/Core>
#include <Eigen/LU>
#include <string>

#include "facecap_pcl/rigid_fit.h"  // RigidTransform, horn_fit
#include "facecap_pcl/take.h"

namespace facecap_pcl {

/// A region's rigid + quadratic deformation of reference positions q:
/// x = R (c + u + L u + Q f(u)) + t, with u = q - c, c the region's
/// reference centroid and f(u) = [x^2, y^2, z^2, xy, yz, zx]
/// (bending, twisting and bulging; Park & Hodgins 2006).
struct QuadraticDeformation {
    RigidTransform rigid;
    Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
    Eigen::Matrix3d linear = Eigen::Matrix3d::Zero();                             ///< L (identity at 0)
    Eigen::Matrix<double, 3, 6> quadratic = Eigen::Matrix<double, 3, 6>::Zero();  ///< Q
    Eigen::Vector3d apply(const Eigen::Vector3d& q) const;
};

struct QuadraticFitOptions {
    /// Weight of the pull toward the identity (L = 0, Q = 0), relative to a
    /// marker residual of the region's size.
    double regularization = 1e-3;
    /// Scale of the robust (Cauchy) loss, as a fraction of the region's size;
    /// 0 disables it.
    double robust_scale = 0.05;
    int max_iterations = 50;
    bool fit_quadratic = true;  ///< false: rigid + linear only
};

struct QuadraticFitSummary {
    std::string status;  ///< Ceres termination ("CONVERGENCE", "NO_CONVERGENCE", ...)
    int iterations = 0;
    double initial_cost = 0.0, final_cost = 0.0;
    double rms_residual = 0.0;  ///< at the markers, take units
};

struct QuadraticFitResult {
    QuadraticDeformation deformation;
    QuadraticFitSummary summary;
};

/// Fits the deformation of reference points `ref` (#N by 3) onto `cur`
/// (#N by 3) with per-point `weights` (or empty). Starts from `init` (the
/// previous frame's, for a warm start) or, when null, from Horn's rigid fit.
QuadraticFitResult fit_quadratic(const Eigen::Ref<const RowMatrixX3d>& ref, const Eigen::Ref<const RowMatrixX3d>& cur,
                                 const Eigen::VectorXd& weights = Eigen::VectorXd(),
                                 const QuadraticDeformation* init = nullptr, const QuadraticFitOptions& options = {});

/// Radial-basis interpolation over centers c_k (#K by 3) with the kernel
/// phi(r) = r (the 3-D biharmonic spline), plus an affine term unless
/// `affine` is false (when an earlier stage already carries the low-order
/// part; the distance matrix of distinct points is never singular). The
/// system is factored once; each frame is one solve.
class RbfInterpolant {
public:
    /// \throws std::invalid_argument for too few centers (4 with the affine
    ///         term, 1 without) or degenerate ones.
    /// `smoothing` > 0 is added to the kernel's diagonal: the interpolant
    /// then approximates instead of passing through the values (a smoothing
    /// spline), which resists noise at the centers.
    explicit RbfInterpolant(const Eigen::Ref<const RowMatrixX3d>& centers, bool affine = true, double smoothing = 0.0);
    /// Coefficients for `values` (#K by 3) at the centers: (#K + 4) by 3.
    Eigen::MatrixX3d solve(const Eigen::Ref<const RowMatrixX3d>& values) const;
    /// The interpolant at `points` (#P by 3).
    RowMatrixX3d evaluate(const Eigen::Ref<const RowMatrixX3d>& points, const Eigen::MatrixX3d& coefficients) const;
    std::size_t num_centers() const { return static_cast<std::size_t>(centers_.rows()); }
    bool affine() const { return affine_; }

private:
    RowMatrixX3d centers_;
    bool affine_ = true;
    Eigen::PartialPivLU<Eigen::MatrixXd> lu_;
};

}  // namespace facecap_pcl
