// SPDX-License-Identifier: MIT
// facecap_pcl: local frames and neighbor predictions.
#include "facecap_pcl/local_coords.h"

#include <Eigen/Dense>
#include <Eigen/SVD>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace facecap_pcl {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

inline Eigen::Map<const Eigen::Vector3d> row(const double* p, int i) {
    return Eigen::Map<const Eigen::Vector3d>(p + 3 * i);
}

}  // namespace

FrameMethod parse_frame_method(const std::string& name) {
    if (name == "fit") return FrameMethod::kFit;
    if (name == "lipman") return FrameMethod::kLipman;
    throw std::invalid_argument("unknown frame method '" + name + "' (expected 'fit' or 'lipman')");
}

std::string to_string(FrameMethod method) { return method == FrameMethod::kFit ? "fit" : "lipman"; }

NeighborWeighting parse_weighting(const std::string& name) {
    if (name == "uniform") return NeighborWeighting::kUniform;
    if (name == "residual") return NeighborWeighting::kResidual;
    throw std::invalid_argument("unknown neighbor weighting '" + name +
                                "' (expected 'uniform' or 'residual')");
}

std::string to_string(NeighborWeighting weighting) {
    return weighting == NeighborWeighting::kUniform ? "uniform" : "residual";
}

void gather_frame(const Take& take, const std::vector<int>& columns, std::size_t f,
                  std::vector<double>& out) {
    out.resize(columns.size() * 3);
    const double* src = take.positions_data() + f * take.num_markers() * 3;
    for (std::size_t i = 0; i < columns.size(); ++i)
        for (int c = 0; c < 3; ++c) out[i * 3 + c] = src[columns[i] * 3 + c];
}

LocalPredictor::LocalPredictor(const MarkerMesh& mesh, FrameMethod method,
                               NeighborWeighting weighting, double residual_floor)
    : mesh_(&mesh),
      method_(method),
      weighting_(method == FrameMethod::kFit ? weighting : NeighborWeighting::kUniform),
      floor2_(std::pow(residual_floor * mesh.mean_edge_length(), 2)) {}

int LocalPredictor::present_neighbors(int i, const double* positions) const {
    int n = 0;
    for (int k : mesh_->neighbors(i)) n += finite3(positions + 3 * k);
    return n;
}

bool LocalPredictor::lipman_frame(int j, const std::vector<int>& subset, const double* positions,
                                  bool reference, Eigen::Matrix3d* frame) const {
    const RowMatrixX3d& ref = mesh_->reference();
    auto p = [&](int k) -> Eigen::Vector3d {
        return reference ? Eigen::Vector3d(ref.row(k).transpose()) : Eigen::Vector3d(row(positions, k));
    };
    const Eigen::Vector3d pj = p(j);
    // Mean normal of the triangles around j whose corners are all in the subset.
    Eigen::Vector3d n = Eigen::Vector3d::Zero();
    auto in_subset = [&](int k) {
        for (int s : subset)
            if (s == k) return true;
        return false;
    };
    for (int t : mesh_->incident_triangles(j)) {
        const auto tri = mesh_->triangles().row(t);
        int a = -1, b = -1;
        for (int c = 0; c < 3; ++c)
            if (tri(c) == j) a = tri((c + 1) % 3), b = tri((c + 2) % 3);
        if (a < 0 || !in_subset(a) || !in_subset(b)) continue;
        n += ((p(a) - pj).cross(p(b) - pj)).normalized();
    }
    if (n.squaredNorm() < 1e-24) n = (p(subset[0]) - pj).cross(p(subset[1]) - pj);
    const double nn = n.norm();
    if (!(nn > 1e-12)) return false;
    n /= nn;
    Eigen::Vector3d b = p(subset[0]) - pj;
    b -= b.dot(n) * n;
    const double bn = b.norm();
    if (!(bn > 1e-12)) return false;
    b /= bn;
    frame->col(0) = b;
    frame->col(1) = n.cross(b);
    frame->col(2) = n;
    return true;
}

bool LocalPredictor::relative_rotation(int j, const double* positions, Eigen::Matrix3d* rotation,
                                       int exclude_a, int exclude_b) const {
    if (!finite3(positions + 3 * j)) return false;
    const std::vector<int>& nbrs = mesh_->neighbors(j);
    const RowMatrixX3d& ref = mesh_->reference();
    if (method_ == FrameMethod::kFit) {
        // Kabsch without a general SVD (the hot spot of every stage): with
        // h = U S V^T, the eigenvectors of h^T h (closed form) are V, u_i =
        // h v_i / s_i, and R = v1 u1^T + v2 u2^T + det(V) v3 (u1 x u2)^T,
        // which also holds for a planar neighborhood (s3 = 0).
        const Eigen::Vector3d pj = row(positions, j);
        const Eigen::Vector3d qj = ref.row(j).transpose();
        Eigen::Matrix3d h = Eigen::Matrix3d::Zero();
        int used = 0;
        for (int k : nbrs) {
            if (k == exclude_a || k == exclude_b || !finite3(positions + 3 * k)) continue;
            h.noalias() += (ref.row(k).transpose() - qj) * (row(positions, k) - pj).transpose();
            ++used;
        }
        if (used < 2) return false;
        Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig;
        eig.computeDirect(h.transpose() * h);
        const Eigen::Matrix3d& v = eig.eigenvectors();  // ascending eigenvalues: v.col(2) is the largest
        const Eigen::Vector3d v1 = v.col(2), v2 = v.col(1), v3 = v1.cross(v2);
        const Eigen::Vector3d a1 = h * v1, a2 = h * v2;
        const double s1 = a1.norm(), s2 = a2.norm();
        if (!(s1 > 0.0) || !(s2 > 1e-9 * s1)) return false;  // collinear neighborhood
        const Eigen::Vector3d u1 = a1 / s1;
        const Eigen::Vector3d u2 = (a2 - u1.dot(a2) * u1).normalized();
        // v3 = v1 x v2, so det([v1 v2 v3]) = 1.
        *rotation = v1 * u1.transpose() + v2 * u2.transpose() + v3 * u1.cross(u2).transpose();
        return true;
    }
    std::vector<int> subset;
    subset.reserve(nbrs.size());
    for (int k : nbrs)
        if (k != exclude_a && k != exclude_b && finite3(positions + 3 * k)) subset.push_back(k);
    if (subset.size() < 2) return false;
    Eigen::Matrix3d cur, refr;
    if (!lipman_frame(j, subset, positions, false, &cur) || !lipman_frame(j, subset, positions, true, &refr))
        return false;
    *rotation = cur * refr.transpose();
    return true;
}

bool LocalPredictor::predict_from(int j, int i, const double* positions, Eigen::Vector3d* out,
                                  int exclude, double* residual) const {
    Eigen::Matrix3d r;
    if (!relative_rotation(j, positions, &r, i, exclude)) return false;
    const RowMatrixX3d& ref = mesh_->reference();
    if (method_ == FrameMethod::kLipman) {
        *out = row(positions, j) + r * (ref.row(i) - ref.row(j)).transpose();
        if (residual) *residual = 0.0;
        return true;
    }
    Eigen::Vector3d cp = row(positions, j), cq = ref.row(j).transpose();
    int n = 1;
    for (int k : mesh_->neighbors(j))
        if (k != i && k != exclude && finite3(positions + 3 * k)) {
            cp += row(positions, k);
            cq += ref.row(k).transpose();
            ++n;
        }
    cp /= n;
    cq /= n;
    *out = cp + r * (ref.row(i).transpose() - cq);
    if (residual) {
        double sum = (row(positions, j) - cp - r * (ref.row(j).transpose() - cq)).squaredNorm();
        for (int k : mesh_->neighbors(j))
            if (k != i && k != exclude && finite3(positions + 3 * k))
                sum += (row(positions, k) - cp - r * (ref.row(k).transpose() - cq)).squaredNorm();
        *residual = sum / n;
    }
    return true;
}

int LocalPredictor::predict(int i, const double* positions, Eigen::Vector3d* out, int exclude) const {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero(), one;
    double wsum = 0.0, res = 0.0;
    const bool weighted = weighting_ == NeighborWeighting::kResidual;
    int n = 0;
    for (int j : mesh_->neighbors(i)) {
        if (j == exclude || !finite3(positions + 3 * j)) continue;
        if (predict_from(j, i, positions, &one, exclude, weighted ? &res : nullptr)) {
            const double w = weighted ? 1.0 / (floor2_ + res) : 1.0;
            sum += w * one;
            wsum += w;
            ++n;
        }
    }
    if (n > 0) *out = sum / wsum;
    return n;
}

LocalCoordinates local_coordinates(const Take& take, const MarkerMesh& mesh, FrameMethod method) {
    check_coordinates(take, "local_coordinates");
    const std::vector<int> cols = mesh_to_take_columns(mesh, take);
    LocalPredictor pred(mesh, method);
    LocalCoordinates out;
    for (std::size_t i = 0; i < mesh.num_markers(); ++i)
        for (int j : mesh.neighbors(i)) out.edges.emplace_back(static_cast<int>(i), j);
    const std::size_t e = out.edges.size();
    out.values.assign(take.num_frames() * e * 3, kNaN);
    std::vector<double> pos;
    for (std::size_t f = 0; f < take.num_frames(); ++f) {
        gather_frame(take, cols, f, pos);
        int last_i = -1;
        bool ok = false;
        Eigen::Matrix3d to_local;
        for (std::size_t k = 0; k < e; ++k) {
            const auto [i, j] = out.edges[k];
            if (i != last_i) {
                last_i = i;
                Eigen::Matrix3d r;
                ok = pred.relative_rotation(i, pos.data(), &r);
                to_local = r.transpose();
            }
            if (!ok || !finite3(pos.data() + 3 * j)) continue;
            const Eigen::Vector3d v = to_local * (row(pos.data(), j) - row(pos.data(), i));
            for (int c = 0; c < 3; ++c) out.values[(f * e + k) * 3 + c] = v(c);
        }
    }
    return out;
}

}  // namespace facecap_pcl
