// SPDX-License-Identifier: MIT
// facecap_pcl: local frames and neighbor predictions.
#include "facecap_pcl/local_coords.h"

#include <Eigen/Dense>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace facecap_pcl {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

inline Eigen::Map<const Eigen::Vector3d> row(const double* p, int i) {
    return Eigen::Map<const Eigen::Vector3d>(p + 3 * i);
}

// Kabsch without a general SVD (the hot spot of every stage): with
// h = U S V^T, the eigenvectors of h^T h (closed form) are V, u_i =
// h v_i / s_i, and R = v1 u1^T + v2 u2^T + det(V) v3 (u1 x u2)^T,
// which also holds for a planar neighborhood (s3 = 0). h is the
// cross-covariance sum (reference offset) (current offset)^T; R maps
// reference offsets onto current ones. false: a collinear neighborhood.
bool kabsch(const Eigen::Matrix3d& h, Eigen::Matrix3d* rotation) {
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

// The rotation of k = h^T (current x reference) refined from a nearby
// rotation r by Newton steps on the polar decomposition: with a = r^T k
// and s its symmetric part, the step w solves (tr(s) I - s) w = vee(a -
// a^T), and r <- r * cayley(w). Converges quadratically; false (the caller
// then solves exactly) when the start is far, the system is singular or
// the neighborhood is nearly collinear.
bool refine_rotation(const Eigen::Matrix3d& k, Eigen::Matrix3d* r) {
    // Nearly collinear (s2 / s1 below 1e-6): the exact fit decides.
    const Eigen::Matrix3d b = k.transpose() * k;
    const double e1 = b.trace();
    const double e2 = b(0, 0) * b(1, 1) - b(0, 1) * b(1, 0) + b(0, 0) * b(2, 2) - b(0, 2) * b(2, 0) +
                      b(1, 1) * b(2, 2) - b(1, 2) * b(2, 1);
    if (!(e1 > 0.0) || !(e2 > 1e-12 * e1 * e1)) return false;
    for (int step = 0; step < 4; ++step) {
        const Eigen::Matrix3d a = r->transpose() * k;
        const Eigen::Vector3d g(a(2, 1) - a(1, 2), a(0, 2) - a(2, 0), a(1, 0) - a(0, 1));
        // m = tr(s) I - s for the symmetric part s of a, solved by its adjugate;
        // m is positive definite near the optimum (Sylvester), else the start
        // was not near it.
        const double t = a(0, 0) + a(1, 1) + a(2, 2);
        const double m00 = t - a(0, 0), m11 = t - a(1, 1), m22 = t - a(2, 2);
        const double m01 = -0.5 * (a(0, 1) + a(1, 0)), m02 = -0.5 * (a(0, 2) + a(2, 0)),
                     m12 = -0.5 * (a(1, 2) + a(2, 1));
        const double c00 = m11 * m22 - m12 * m12, c01 = m02 * m12 - m01 * m22, c02 = m01 * m12 - m02 * m11;
        const double det = m00 * c00 + m01 * c01 + m02 * c02;
        if (!(m00 > 0.0) || !(m00 * m11 - m01 * m01 > 0.0) || !(det > 0.0)) return false;
        const double c11 = m00 * m22 - m02 * m02, c12 = m01 * m02 - m00 * m12, c22 = m00 * m11 - m01 * m01;
        const Eigen::Vector3d w = Eigen::Vector3d(c00 * g(0) + c01 * g(1) + c02 * g(2),
                                                  c01 * g(0) + c11 * g(1) + c12 * g(2),
                                                  c02 * g(0) + c12 * g(1) + c22 * g(2)) / det;
        const double w2 = w.squaredNorm();
        if (!(w2 < 0.04)) return false;  // more than about 0.2 rad away
        // Cayley: the rotation of the quaternion (1, w / 2), normalized.
        const Eigen::Quaterniond dq(1.0, 0.5 * w(0), 0.5 * w(1), 0.5 * w(2));
        *r = *r * dq.normalized().toRotationMatrix();
        // Quadratic convergence: the error left is about |w|^2, below 1e-10 rad.
        if (w2 < 1e-10) return true;
    }
    return false;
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
        const Eigen::Vector3d pj = row(positions, j);
        const Eigen::Vector3d qj = ref.row(j).transpose();
        Eigen::Matrix3d h = Eigen::Matrix3d::Zero();
        int used = 0;
        for (int k : nbrs) {
            if (k == exclude_a || k == exclude_b || !finite3(positions + 3 * k)) continue;
            h.noalias() += (ref.row(k).transpose() - qj) * (row(positions, k) - pj).transpose();
            ++used;
        }
        return used >= 2 && kabsch(h, rotation);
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

void LocalPredictor::predict_all(const double* positions, double* out, int* counts, const std::uint8_t* want,
                                 bool target_in_frames) const {
    const std::size_t m = mesh_->num_markers();
    std::fill(out, out + 3 * m, kNaN);
    std::fill(counts, counts + m, 0);
    if (method_ != FrameMethod::kFit) {
        // Lipman frames are cheap: marker by marker (the target never in them).
        for (std::size_t i = 0; i < m; ++i) {
            if (want && !want[i]) continue;
            Eigen::Vector3d p;
            counts[i] = predict(static_cast<int>(i), positions, &p);
            if (counts[i] > 0) Eigen::Map<Eigen::Vector3d>(out + 3 * i) = p;
        }
        return;
    }
    const RowMatrixX3d& ref = mesh_->reference();
    const bool weighted = weighting_ == NeighborWeighting::kResidual;
    thread_local std::vector<double> wsum;
    thread_local std::vector<Eigen::Vector3d> sum;
    wsum.assign(m, 0.0);
    sum.assign(m, Eigen::Vector3d::Zero());
    // Per marker j: one exact fit of all its present neighbors, then for each
    // neighbor i to predict, the fit without i by a rank-one downdate of the
    // cross-covariance and a Newton refinement from the full fit (exactly
    // predict_from(j, i), to the refinement's 1e-10 rad), or with
    // `target_in_frames` the full fit itself. The centroids never hold i.
    thread_local std::vector<Eigen::Vector3d> a, b;  // reference and current offsets from j
    thread_local std::vector<std::uint8_t> present;
    for (std::size_t j = 0; j < m; ++j) {
        const double* pj = positions + 3 * j;
        if (!finite3(pj)) continue;
        const std::vector<int>& nbrs = mesh_->neighbors(j);
        bool needed = false;
        for (int i : nbrs) needed = needed || !want || want[i];
        if (!needed) continue;
        const Eigen::Vector3d qj = ref.row(static_cast<Eigen::Index>(j)).transpose();
        a.assign(nbrs.size(), Eigen::Vector3d::Zero());
        b.assign(nbrs.size(), Eigen::Vector3d::Zero());
        Eigen::Matrix3d k = Eigen::Matrix3d::Zero();  // sum of b a^T
        Eigen::Vector3d sa = Eigen::Vector3d::Zero(), sb = Eigen::Vector3d::Zero();
        double aa = 0.0, bb = 0.0;
        int used = 0;
        present.assign(nbrs.size(), 0);
        for (std::size_t t = 0; t < nbrs.size(); ++t) {
            const int q = nbrs[t];
            if (!finite3(positions + 3 * q)) continue;
            present[t] = 1;
            a[t] = ref.row(q).transpose() - qj;
            b[t] = row(positions, q) - row(positions, static_cast<int>(j));
            k.noalias() += b[t] * a[t].transpose();
            sa += a[t], sb += b[t];
            aa += a[t].squaredNorm(), bb += b[t].squaredNorm();
            ++used;
        }
        Eigen::Matrix3d full;
        const bool have_full = used >= 2 && kabsch(k.transpose(), &full);
        for (std::size_t t = 0; t < nbrs.size(); ++t) {
            const int i = nbrs[t];
            if (want && !want[i]) continue;
            // The fit of j's neighbors other than i.
            Eigen::Matrix3d ki = k, r = full;
            Eigen::Vector3d sai = sa, sbi = sb;
            double aai = aa, bbi = bb;
            int n = used;
            if (present[t]) {
                ki.noalias() -= b[t] * a[t].transpose();
                sai -= a[t], sbi -= b[t];
                aai -= a[t].squaredNorm(), bbi -= b[t].squaredNorm();
                --n;
            }
            if (n < 2) continue;
            bool ok = present[t] && !target_in_frames ? have_full && refine_rotation(ki, &r) : have_full;
            if (!ok && present[t] && !target_in_frames) ok = kabsch(ki.transpose(), &r);
            if (!ok) continue;
            // Centroids of j and its usable neighbors (j's own offset is 0).
            const double inv = 1.0 / (n + 1);
            const Eigen::Vector3d ca = sai * inv, cb = sbi * inv;
            const Eigen::Vector3d ai = ref.row(i).transpose() - qj;
            const Eigen::Vector3d est = row(positions, static_cast<int>(j)) + cb + r * (ai - ca);
            double w = 1.0;
            if (weighted) {
                // Mean squared residual of the fit about the centroids, from the moments.
                const double ss = bbi + aai - 2.0 * (r.transpose() * ki).trace() - (n + 1) * (cb - r * ca).squaredNorm();
                w = 1.0 / (floor2_ + std::max(ss, 0.0) * inv);
            }
            sum[i] += w * est;
            wsum[i] += w;
            ++counts[i];
        }
    }
    for (std::size_t i = 0; i < m; ++i)
        if (counts[i] > 0) Eigen::Map<Eigen::Vector3d>(out + 3 * i) = sum[i] / wsum[i];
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
