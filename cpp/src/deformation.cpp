// SPDX-License-Identifier: MIT
// facecap_pcl: quadratic deformation (Ceres) and RBF interpolation.
#include "facecap_pcl/deformation.h"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <Eigen/Dense>
#include <cmath>
#include <stdexcept>

#include "detail/point_weights.h"

namespace facecap_pcl {
namespace {

template <typename T>
void quad_features(const T* u, T* f) {
    f[0] = u[0] * u[0];
    f[1] = u[1] * u[1];
    f[2] = u[2] * u[2];
    f[3] = u[0] * u[1];
    f[4] = u[1] * u[2];
    f[5] = u[2] * u[0];
}

// One marker: sqrt(w) (R (c + u + L u + Q f(u)) + t - p).
struct MarkerCost {
    Eigen::Vector3d u, c, p;
    double sw;
    template <typename T>
    bool operator()(const T* aa, const T* t, const T* l, const T* q, T* r) const {
        const T uu[3] = {T(u.x()), T(u.y()), T(u.z())};
        T f[6];
        quad_features(uu, f);
        T local[3];
        for (int i = 0; i < 3; ++i) {
            local[i] = T(c(i)) + uu[i];
            for (int j = 0; j < 3; ++j) local[i] += l[3 * i + j] * uu[j];
            for (int j = 0; j < 6; ++j) local[i] += q[6 * i + j] * f[j];
        }
        T world[3];
        ceres::AngleAxisRotatePoint(aa, local, world);
        for (int i = 0; i < 3; ++i) r[i] = T(sw) * (world[i] + t[i] - T(p(i)));
        return true;
    }
};

// The pull toward the identity: L -> 0, Q -> 0 (Q scaled by the region size).
struct IdentityCost {
    double s_l, s_q;
    template <typename T>
    bool operator()(const T* l, const T* q, T* r) const {
        for (int i = 0; i < 9; ++i) r[i] = T(s_l) * l[i];
        for (int i = 0; i < 18; ++i) r[9 + i] = T(s_q) * q[i];
        return true;
    }
};

}  // namespace

Eigen::Vector3d QuadraticDeformation::apply(const Eigen::Vector3d& q) const {
    const Eigen::Vector3d u = q - centroid;
    double f[6];
    quad_features(u.data(), f);
    const Eigen::Vector3d local =
            centroid + u + linear * u + quadratic * Eigen::Map<const Eigen::Matrix<double, 6, 1>>(f);
    return rigid.apply(local);
}

QuadraticFitResult fit_quadratic(const Eigen::Ref<const RowMatrixX3d>& ref, const Eigen::Ref<const RowMatrixX3d>& cur,
                                 const Eigen::VectorXd& weights, const QuadraticDeformation* init,
                                 const QuadraticFitOptions& options) {
    if (ref.rows() != cur.rows()) throw std::invalid_argument("fit_quadratic: ref and cur differ in size");
    if (ref.rows() < 3) throw std::invalid_argument("fit_quadratic needs at least 3 points");
    const Eigen::VectorXd w = detail::normalized_weights(weights, ref.rows());
    QuadraticFitResult result;
    QuadraticDeformation& d = result.deformation;
    d.centroid = ((w.transpose() * ref) / w.sum()).transpose();
    double size = 0.0;
    for (Eigen::Index k = 0; k < ref.rows(); ++k) size = std::max(size, (ref.row(k).transpose() - d.centroid).norm());
    size = std::max(size, 1e-9);
    if (init) {
        d.rigid = init->rigid;
        d.linear = init->linear;
        d.quadratic = init->quadratic;
    } else {
        d.rigid = horn_fit(ref, cur, w);
        // Horn fits the rotation about the centroid; re-express the translation.
    }
    // Parameters: angle-axis, translation, L (row-major), Q (row-major).
    double aa[3], t[3], l[9], q[18];
    const Eigen::Matrix<double, 3, 3, Eigen::RowMajor> rot = d.rigid.rotation;
    ceres::RotationMatrixToAngleAxis(ceres::RowMajorAdapter3x3(rot.data()), aa);
    for (int i = 0; i < 3; ++i) t[i] = d.rigid.translation(i);
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) l[3 * i + j] = d.linear(i, j);
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 6; ++j) q[6 * i + j] = d.quadratic(i, j);
    ceres::Problem problem;
    for (Eigen::Index k = 0; k < ref.rows(); ++k) {
        if (!(w(k) > 0.0)) continue;
        auto* cost = new ceres::AutoDiffCostFunction<MarkerCost, 3, 3, 3, 9, 18>(new MarkerCost{
                ref.row(k).transpose() - d.centroid, d.centroid, cur.row(k).transpose(), std::sqrt(w(k))});
        ceres::LossFunction* loss =
                options.robust_scale > 0.0 ? new ceres::CauchyLoss(options.robust_scale * size) : nullptr;
        problem.AddResidualBlock(cost, loss, aa, t, l, q);
    }
    const double s_l = std::sqrt(options.regularization * w.sum()) * size;
    problem.AddResidualBlock(
            new ceres::AutoDiffCostFunction<IdentityCost, 27, 9, 18>(new IdentityCost{s_l, s_l * size}), nullptr, l, q);
    if (!options.fit_quadratic) problem.SetParameterBlockConstant(q);
    ceres::Solver::Options so;
    so.linear_solver_type = ceres::DENSE_QR;
    so.max_num_iterations = options.max_iterations;
    so.logging_type = ceres::SILENT;
    so.minimizer_progress_to_stdout = false;
    so.num_threads = 1;
    ceres::Solver::Summary summary;
    ceres::Solve(so, &problem, &summary);
    Eigen::Matrix<double, 3, 3, Eigen::RowMajor> r;
    ceres::AngleAxisToRotationMatrix(aa, ceres::RowMajorAdapter3x3(r.data()));
    d.rigid.rotation = r;
    d.rigid.translation = Eigen::Vector3d(t[0], t[1], t[2]);
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) d.linear(i, j) = l[3 * i + j];
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 6; ++j) d.quadratic(i, j) = q[6 * i + j];
    QuadraticFitSummary& s = result.summary;
    s.status = ceres::TerminationTypeToString(summary.termination_type);
    s.iterations = static_cast<int>(summary.iterations.size());
    s.initial_cost = summary.initial_cost;
    s.final_cost = summary.final_cost;
    double ss = 0.0;
    for (Eigen::Index k = 0; k < ref.rows(); ++k)
        ss += (d.apply(ref.row(k).transpose()) - cur.row(k).transpose()).squaredNorm();
    s.rms_residual = std::sqrt(ss / static_cast<double>(ref.rows()));
    return result;
}

RbfInterpolant::RbfInterpolant(const Eigen::Ref<const RowMatrixX3d>& centers, bool affine, double smoothing)
    : centers_(centers), affine_(affine) {
    if (!(smoothing >= 0.0) || !std::isfinite(smoothing)) throw std::invalid_argument("RBF smoothing must be >= 0");
    const Eigen::Index k = centers_.rows(), extra = affine ? 4 : 0;
    if (k < (affine ? 4 : 1))
        throw std::invalid_argument(affine ? "an RBF interpolant with an affine term needs at least 4 centers"
                                           : "an RBF interpolant needs at least 1 center");
    Eigen::MatrixXd a = Eigen::MatrixXd::Zero(k + extra, k + extra);
    for (Eigen::Index i = 0; i < k; ++i) {
        for (Eigen::Index j = 0; j < k; ++j) a(i, j) = (centers_.row(i) - centers_.row(j)).norm();
        a(i, i) -= smoothing;  // phi = r is conditionally negative definite: smoothing enters with a minus
        if (!affine) continue;
        a(i, k) = a(k, i) = 1.0;
        for (int c = 0; c < 3; ++c) a(i, k + 1 + c) = a(k + 1 + c, i) = centers_(i, c);
    }
    lu_.compute(a);
    const double det = lu_.determinant();
    if (!(std::abs(det) > 0.0) || !std::isfinite(det) || lu_.rcond() < 1e-12)
        throw std::invalid_argument("RBF centers are degenerate (coincident, or coplanar with an affine term)");
}

Eigen::MatrixX3d RbfInterpolant::solve(const Eigen::Ref<const RowMatrixX3d>& values) const {
    const Eigen::Index k = centers_.rows();
    if (values.rows() != k) throw std::invalid_argument("RBF values need one row per center");
    Eigen::MatrixX3d rhs = Eigen::MatrixX3d::Zero(k + (affine_ ? 4 : 0), 3);
    rhs.topRows(k) = values;
    return lu_.solve(rhs);
}

RowMatrixX3d RbfInterpolant::evaluate(const Eigen::Ref<const RowMatrixX3d>& points,
                                      const Eigen::MatrixX3d& coef) const {
    const Eigen::Index k = centers_.rows();
    if (coef.rows() != k + (affine_ ? 4 : 0)) throw std::invalid_argument("RBF coefficients of the wrong size");
    RowMatrixX3d out(points.rows(), 3);
    for (Eigen::Index p = 0; p < points.rows(); ++p) {
        Eigen::RowVector3d v = Eigen::RowVector3d::Zero();
        if (affine_) v = coef.row(k) + points.row(p) * coef.middleRows(k + 1, 3);
        for (Eigen::Index i = 0; i < k; ++i) v += (points.row(p) - centers_.row(i)).norm() * coef.row(i);
        out.row(p) = v;
    }
    return out;
}

}  // namespace facecap_pcl
