// SPDX-License-Identifier: MIT
// facecap_pcl: registration of a face mesh to the markers and its per-region
// deformation (Park 2010 §5, Park & Hodgins 2006 §3).
#include "facecap_pcl/face_model.h"

#include <pcl/point_types.h>

#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <iomanip>
#include <limits>
#include <queue>
#include <set>
#include <sstream>
#include <stdexcept>
#include <unordered_map>

#include "detail/kdtree.h"

namespace facecap_pcl {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// Closest point of triangle abc to p as barycentric weights (Ericson,
// Real-Time Collision Detection, §5.1.5).
Eigen::Vector3d closest_barycentric(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                    const Eigen::Vector3d& c) {
    const Eigen::Vector3d ab = b - a, ac = c - a, ap = p - a;
    const double d1 = ab.dot(ap), d2 = ac.dot(ap);
    if (d1 <= 0 && d2 <= 0) return {1, 0, 0};
    const Eigen::Vector3d bp = p - b;
    const double d3 = ab.dot(bp), d4 = ac.dot(bp);
    if (d3 >= 0 && d4 <= d3) return {0, 1, 0};
    const double vc = d1 * d4 - d3 * d2;
    if (vc <= 0 && d1 >= 0 && d3 <= 0) {
        const double v = d1 / (d1 - d3);
        return {1 - v, v, 0};
    }
    const Eigen::Vector3d cp = p - c;
    const double d5 = ab.dot(cp), d6 = ac.dot(cp);
    if (d6 >= 0 && d5 <= d6) return {0, 0, 1};
    const double vb = d5 * d2 - d1 * d6;
    if (vb <= 0 && d2 >= 0 && d6 <= 0) {
        const double w = d2 / (d2 - d6);
        return {1 - w, 0, w};
    }
    const double va = d3 * d6 - d5 * d4;
    if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
        const double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return {0, 1 - w, w};
    }
    const double denom = 1.0 / (va + vb + vc);
    const double v = vb * denom, w = vc * denom;
    return {1 - v - w, v, w};
}

template <typename V>
Eigen::Vector3d on_triangle(const V& verts, const Triangles& faces, int t, const Eigen::Vector3d& bary) {
    Eigen::Vector3d x = Eigen::Vector3d::Zero();
    for (int i = 0; i < 3; ++i) x += bary(i) * verts.row(faces(t, i)).transpose();
    return x;
}

double smoothstep(double x) {
    x = std::clamp(x, 0.0, 1.0);
    return x * x * (3.0 - 2.0 * x);
}

// Dijkstra over the mesh edges from a surface point (seeded at its triangle's corners).
std::vector<double> geodesic_from(const std::vector<std::vector<std::pair<int, double>>>& adj,
                                  const RowMatrixX3d& verts, const Triangles& faces, const SurfacePoint& s) {
    std::vector<double> dist(adj.size(), kInf);
    using Item = std::pair<double, int>;
    std::priority_queue<Item, std::vector<Item>, std::greater<Item>> queue;
    for (int i = 0; i < 3; ++i) {
        const int v = faces(s.triangle, i);
        const double d = (verts.row(v).transpose() - s.position).norm();
        if (d < dist[v]) {
            dist[v] = d;
            queue.push({d, v});
        }
    }
    while (!queue.empty()) {
        const auto [d, v] = queue.top();
        queue.pop();
        if (d > dist[v]) continue;
        for (const auto& [u, len] : adj[v]) {
            if (d + len < dist[u]) {
                dist[u] = d + len;
                queue.push({dist[u], u});
            }
        }
    }
    return dist;
}

QuadraticDeformation as_deformation(const RigidTransform& rigid) {
    QuadraticDeformation d;
    d.rigid = rigid;
    return d;
}

}  // namespace

// --- RegionMap --------------------------------------------------------------

void RegionMap::assign(const std::string& marker, const std::string& region, double weight) {
    if (std::find(regions.begin(), regions.end(), region) == regions.end()) regions.push_back(region);
    weights[marker][region] = weight;
}

std::vector<std::string> RegionMap::members(const std::string& region) const {
    std::vector<std::string> out;
    for (const auto& [marker, w] : weights) {
        const auto it = w.find(region);
        if (it != w.end() && it->second > 0.0) out.push_back(marker);
    }
    return out;
}

void RegionMap::validate() const {
    if (regions.empty()) throw std::invalid_argument("the region map has no regions");
    std::set<std::string> seen;
    for (const auto& r : regions) {
        if (r.empty()) throw std::invalid_argument("the region map has a region with an empty name");
        if (!seen.insert(r).second) throw std::invalid_argument("region '" + r + "' is listed twice");
    }
    for (const auto& [marker, w] : weights) {
        double sum = 0.0;
        for (const auto& [region, value] : w) {
            if (!seen.count(region))
                throw std::invalid_argument("marker '" + marker + "' names unknown region '" + region + "'");
            if (!std::isfinite(value) || value < 0.0)
                throw std::invalid_argument("marker '" + marker + "' has an invalid weight for region '" + region +
                                            "' (must be finite and >= 0)");
            sum += value;
        }
        if (!(sum > 0.0)) throw std::invalid_argument("marker '" + marker + "' has no positive region weight");
    }
    for (const auto& h : head_markers)
        if (!weights.count(h)) throw std::invalid_argument("head marker '" + h + "' is in no region");
}

// --- similarity -----------------------------------------------------------------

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

// --- FaceModel -----------------------------------------------------------------

FaceModel::FaceModel(const Eigen::Ref<const RowMatrixX3d>& vertices, const Triangles& faces,
                     const Take& reference_take, RegionMap regions, const std::map<std::string, int>& correspondences,
                     const FaceModelOptions& options)
    : faces_(faces), regions_(std::move(regions)) {
    check_coordinates(reference_take, "FaceModel");
    const Eigen::Index nv = vertices.rows();
    if (nv < 3 || faces_.rows() < 1) throw std::invalid_argument("the mesh needs at least 3 vertices and 1 face");
    if (!vertices.allFinite()) {
        for (Eigen::Index v = 0; v < nv; ++v)
            if (!vertices.row(v).allFinite())
                throw std::invalid_argument("mesh vertex " + std::to_string(v) + " is not finite");
    }
    for (Eigen::Index t = 0; t < faces_.rows(); ++t) {
        for (int i = 0; i < 3; ++i)
            if (faces_(t, i) < 0 || faces_(t, i) >= nv)
                throw std::invalid_argument("mesh face " + std::to_string(t) + " uses vertex " +
                                            std::to_string(faces_(t, i)) + ", out of range [0, " +
                                            std::to_string(nv) + ")");
        if (faces_(t, 0) == faces_(t, 1) || faces_(t, 1) == faces_(t, 2) || faces_(t, 0) == faces_(t, 2))
            throw std::invalid_argument("mesh face " + std::to_string(t) + " repeats a vertex");
    }
    if (options.fade_end > options.support || options.fade_start > options.fade_end || options.fade_start < 0.0)
        throw std::invalid_argument("FaceModelOptions: need 0 <= fade_start <= fade_end <= support");
    regions_.validate();

    // Markers in take order.
    for (const auto& name : reference_take.names())
        if (regions_.weights.count(name)) markers_.push_back(name);
    for (const auto& [name, w] : regions_.weights)
        if (!reference_take.has_marker(name))
            throw std::invalid_argument("region map marker '" + name + "' is not in the reference take");
    const std::size_t nm = markers_.size();
    if (nm < 3) throw std::invalid_argument("the face model needs at least 3 markers");
    std::vector<std::size_t> take_index(nm);
    for (std::size_t k = 0; k < nm; ++k) take_index[k] = reference_take.marker_index(markers_[k]);

    // Reference pose.
    if (options.reference_frame) {
        if (*options.reference_frame >= reference_take.num_frames())
            throw std::invalid_argument("reference frame " + std::to_string(*options.reference_frame) +
                                        " is past the take's " + std::to_string(reference_take.num_frames()) +
                                        " frames");
        reference_frame_ = static_cast<long>(*options.reference_frame);
    } else {
        for (std::size_t f = 0; f < reference_take.num_frames() && reference_frame_ < 0; ++f) {
            bool all = true;
            for (std::size_t k = 0; k < nm && all; ++k) all = reference_take.at(f, take_index[k]).allFinite();
            if (all) reference_frame_ = static_cast<long>(f);
        }
        if (reference_frame_ < 0)
            throw std::invalid_argument("no frame of the reference take has every marker of the face model");
    }
    reference_.resize(static_cast<Eigen::Index>(nm), 3);
    for (std::size_t k = 0; k < nm; ++k) {
        const Eigen::Vector3d p = reference_take.at(static_cast<std::size_t>(reference_frame_), take_index[k]);
        if (!p.allFinite())
            throw std::invalid_argument("marker '" + markers_[k] + "' is missing in reference frame " +
                                        std::to_string(reference_frame_));
        reference_.row(static_cast<Eigen::Index>(k)) = p.transpose();
    }

    // Region weights alpha (normalized per marker) and the head markers.
    const std::size_t nr = regions_.regions.size();
    marker_weights_ = Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(nm), static_cast<Eigen::Index>(nr));
    for (std::size_t k = 0; k < nm; ++k) {
        const auto& w = regions_.weights.at(markers_[k]);
        for (std::size_t r = 0; r < nr; ++r) {
            const auto it = w.find(regions_.regions[r]);
            if (it != w.end()) marker_weights_(static_cast<Eigen::Index>(k), static_cast<Eigen::Index>(r)) = it->second;
        }
        marker_weights_.row(static_cast<Eigen::Index>(k)) /= marker_weights_.row(static_cast<Eigen::Index>(k)).sum();
    }
    for (std::size_t r = 0; r < nr; ++r)
        if ((marker_weights_.col(static_cast<Eigen::Index>(r)).array() > 0.0).count() < 3)
            throw std::invalid_argument("region '" + regions_.regions[r] + "' needs at least 3 markers");
    for (std::size_t k = 0; k < nm; ++k)
        if (regions_.head_markers.empty() ||
            std::find(regions_.head_markers.begin(), regions_.head_markers.end(), markers_[k]) !=
                    regions_.head_markers.end())
            head_.push_back(static_cast<int>(k));
    if (head_.size() < 3) throw std::invalid_argument("the head fit needs at least 3 markers");

    // 1. Similarity from the correspondences.
    if (correspondences.size() < 3)
        throw std::invalid_argument("registration needs at least 3 marker-to-vertex correspondences, got " +
                                    std::to_string(correspondences.size()));
    RowMatrixX3d src(static_cast<Eigen::Index>(correspondences.size()), 3), dst(src.rows(), 3);
    std::map<std::size_t, int> bound_vertex;
    Eigen::Index row = 0;
    for (const auto& [name, v] : correspondences) {
        const auto it = std::find(markers_.begin(), markers_.end(), name);
        if (it == markers_.end())
            throw std::invalid_argument("correspondence marker '" + name + "' is not a marker of the face model");
        if (v < 0 || v >= nv)
            throw std::invalid_argument("correspondence '" + name + "' names vertex " + std::to_string(v) +
                                        ", out of range [0, " + std::to_string(nv) + ")");
        const auto k = static_cast<std::size_t>(it - markers_.begin());
        src.row(row) = vertices.row(v);
        dst.row(row) = reference_.row(static_cast<Eigen::Index>(k));
        bound_vertex[k] = v;
        ++row;
    }
    alignment_ = similarity_fit(src, dst);
    vertices_.resize(nv, 3);
    for (Eigen::Index v = 0; v < nv; ++v) vertices_.row(v) = alignment_.apply(vertices.row(v).transpose()).transpose();

    // Vertex -> faces, and the k-d tree over the vertices.
    std::vector<std::vector<int>> vertex_faces(static_cast<std::size_t>(nv));
    for (Eigen::Index t = 0; t < faces_.rows(); ++t)
        for (int i = 0; i < 3; ++i) vertex_faces[static_cast<std::size_t>(faces_(t, i))].push_back(static_cast<int>(t));
    // Snap and warp, three passes: each warp moves the surface, so the
    // markers are snapped again to what it became.
    bound_.resize(nm);
    const int passes = options.warp_to_markers ? 3 : 1;
    for (int pass = 0; pass < passes; ++pass) {
        pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
        cloud->resize(static_cast<std::size_t>(nv));
        for (Eigen::Index v = 0; v < nv; ++v)
            (*cloud)[static_cast<std::size_t>(v)] = pcl::PointXYZ(static_cast<float>(vertices_(v, 0)),
                                                                  static_cast<float>(vertices_(v, 1)),
                                                                  static_cast<float>(vertices_(v, 2)));
        detail::KdTree tree;
        tree.set_points(cloud);

        // 2. Snap: a corresponded marker binds to its vertex, the others to the
        // closest point of the triangles around their nearest vertices.
        const int candidates = static_cast<int>(std::min<Eigen::Index>(32, nv));
        std::vector<int> idx(static_cast<std::size_t>(candidates));
        std::vector<float> d2(static_cast<std::size_t>(candidates));
        for (std::size_t k = 0; k < nm; ++k) {
            const Eigen::Vector3d q = reference_.row(static_cast<Eigen::Index>(k)).transpose();
            SurfacePoint& s = bound_[k];
            s = SurfacePoint();
            s.distance = kInf;
            const auto bv = bound_vertex.find(k);
            if (bv != bound_vertex.end()) {
                const auto& around = vertex_faces[static_cast<std::size_t>(bv->second)];
                if (around.empty())
                    throw std::invalid_argument("correspondence '" + markers_[k] + "' names vertex " +
                                                std::to_string(bv->second) + ", which is in no face");
                s.triangle = around.front();
                for (int i = 0; i < 3; ++i) s.barycentric(i) = faces_(s.triangle, i) == bv->second ? 1.0 : 0.0;
            } else {
                const pcl::PointXYZ query(static_cast<float>(q.x()), static_cast<float>(q.y()), static_cast<float>(q.z()));
                const int found = tree.nearest_k_search(query, candidates, idx, d2);
                for (int c = 0; c < found; ++c)
                    for (int t : vertex_faces[static_cast<std::size_t>(idx[static_cast<std::size_t>(c)])]) {
                        const Eigen::Vector3d a = vertices_.row(faces_(t, 0)).transpose(),
                                              b = vertices_.row(faces_(t, 1)).transpose(),
                                              cc = vertices_.row(faces_(t, 2)).transpose();
                        const Eigen::Vector3d bary = closest_barycentric(q, a, b, cc);
                        const double d = (bary(0) * a + bary(1) * b + bary(2) * cc - q).norm();
                        if (d < s.distance) {
                            s.distance = d;
                            s.triangle = t;
                            s.barycentric = bary;
                        }
                    }
                if (s.triangle < 0) throw std::invalid_argument("marker '" + markers_[k] + "' found no mesh face");
            }
            s.position = on_triangle(vertices_, faces_, s.triangle, s.barycentric);
        }

        // 3. Warp the mesh so that the surface passes through the markers.
        if (options.warp_to_markers) {
            RowMatrixX3d centers(static_cast<Eigen::Index>(nm), 3), offsets(static_cast<Eigen::Index>(nm), 3);
            for (std::size_t k = 0; k < nm; ++k) {
                centers.row(static_cast<Eigen::Index>(k)) = bound_[k].position.transpose();
                offsets.row(static_cast<Eigen::Index>(k)) =
                        reference_.row(static_cast<Eigen::Index>(k)) - bound_[k].position.transpose();
            }
            if (offsets.cwiseAbs().maxCoeff() > 0.0) {
                std::optional<RbfInterpolant> warp;
                try {
                    warp.emplace(centers, true);
                } catch (const std::invalid_argument&) {
                    warp.emplace(centers, false);
                }
                vertices_ += warp->evaluate(vertices_, warp->solve(offsets));
            }
        }
    }
    for (std::size_t k = 0; k < nm; ++k) {
        bound_[k].position = on_triangle(vertices_, faces_, bound_[k].triangle, bound_[k].barycentric);
        bound_[k].distance = (bound_[k].position - reference_.row(static_cast<Eigen::Index>(k)).transpose()).norm();
    }

    // Geodesic distances (Dijkstra over the edges) from every marker.
    std::vector<std::vector<std::pair<int, double>>> adj(static_cast<std::size_t>(nv));
    for (Eigen::Index t = 0; t < faces_.rows(); ++t)
        for (int i = 0; i < 3; ++i) {
            const int a = faces_(t, i), b = faces_(t, (i + 1) % 3);
            const double len = (vertices_.row(a) - vertices_.row(b)).norm();
            adj[static_cast<std::size_t>(a)].push_back({b, len});
            adj[static_cast<std::size_t>(b)].push_back({a, len});
        }
    std::vector<std::vector<double>> geo(nm);
    for (std::size_t k = 0; k < nm; ++k) geo[k] = geodesic_from(adj, vertices_, faces_, bound_[k]);
    std::vector<double> nearest(nm, kInf);
    for (std::size_t k = 0; k < nm; ++k)
        for (std::size_t j = 0; j < nm; ++j) {
            if (j == k) continue;
            double d = 0.0;
            for (int i = 0; i < 3; ++i)
                d += bound_[j].barycentric(i) * geo[k][static_cast<std::size_t>(faces_(bound_[j].triangle, i))];
            nearest[k] = std::min(nearest[k], d);
        }
    std::vector<double> sorted = nearest;
    std::nth_element(sorted.begin(), sorted.begin() + static_cast<long>(nm / 2), sorted.end());
    spacing_ = sorted[nm / 2];
    if (!std::isfinite(spacing_) || !(spacing_ > 0.0))
        throw std::invalid_argument("the markers' surface points are not connected on the mesh");

    // Vertex weights beta: compactly supported Shepard weights over the
    // markers (exact at a marker, zero beyond `support` spacings), faded into
    // the rigid head motion away from every marker.
    const double h = options.support * spacing_, r0 = options.fade_start * spacing_, r1 = options.fade_end * spacing_;
    vertex_weights_ = Eigen::MatrixXd::Zero(nv, static_cast<Eigen::Index>(nr + 1));
    for (Eigen::Index v = 0; v < nv; ++v) {
        Eigen::VectorXd acc = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(nr));
        double total = 0.0, dmin = kInf;
        for (std::size_t k = 0; k < nm; ++k) {
            const double d = geo[k][static_cast<std::size_t>(v)];
            dmin = std::min(dmin, d);
            if (!(d < h)) continue;
            const double w = d < 1e-12 * h ? 1e24 : std::pow((h - d) / (h * d), 2);
            acc += w * marker_weights_.row(static_cast<Eigen::Index>(k)).transpose();
            total += w;
        }
        const double near = r1 > r0 ? 1.0 - smoothstep((dmin - r0) / (r1 - r0)) : (dmin <= r0 ? 1.0 : 0.0);
        if (total > 0.0) vertex_weights_.row(v).head(static_cast<Eigen::Index>(nr)) = near * acc.transpose() / total;
        vertex_weights_(v, static_cast<Eigen::Index>(nr)) =
                1.0 - vertex_weights_.row(v).head(static_cast<Eigen::Index>(nr)).sum();
    }
}

std::string DeformReport::summary() const {
    std::ostringstream s;
    s << "deformed " << frames << " frames, stages";
    for (const auto& st : stages) s << " " << st;
    s << ", in " << std::fixed << std::setprecision(2) << seconds << " s\n";
    s << std::left << std::setw(18) << "region" << std::right << std::setw(8) << "markers" << std::setw(15)
      << "not converged" << std::setw(9) << "max iter" << std::setw(10) << "mean rms" << std::setw(10) << "max rms"
      << std::setw(12) << "worst frame" << std::setw(10) << "fallback" << "\n";
    for (const auto& r : regions)
        s << std::left << std::setw(18) << r.name << std::right << std::setw(8) << r.markers.size() << std::setw(15)
          << r.not_converged << std::setw(9) << r.max_iterations << std::setw(10) << std::setprecision(4)
          << r.mean_rms_residual << std::setw(10) << r.max_rms_residual << std::setw(12) << r.worst_frame
          << std::setw(10) << r.fallback_frames << "\n";
    s << "frames with flipped triangles: " << frames_with_flips << " of " << frames << "\n";
    return s.str();
}

DeformResult FaceModel::deform(const Take& take, const DeformOptions& options, const ProgressFn& progress) const {
    const auto start = std::chrono::steady_clock::now();
    bool quadratic = false, rbf = false;
    for (const auto& s : options.stages) {
        if (s == "quadratic") quadratic = true;
        else if (s == "rbf") rbf = true;
        else if (s != "rigid")
            throw std::invalid_argument("unknown deformation stage '" + s + "' (rigid, quadratic, rbf)");
    }
    check_coordinates(take, "deform");
    const std::size_t nm = markers_.size(), nr = regions_.regions.size(), nf = take.num_frames();
    const auto nv = static_cast<std::size_t>(vertices_.rows());
    std::vector<std::size_t> take_index(nm);
    for (std::size_t k = 0; k < nm; ++k) {
        if (!take.has_marker(markers_[k]))
            throw std::invalid_argument("face model marker '" + markers_[k] + "' is not in the take");
        take_index[k] = take.marker_index(markers_[k]);
    }
    std::vector<bool> excluded(nm, false);
    for (const auto& name : options.exclude_markers) {
        const auto it = std::find(markers_.begin(), markers_.end(), name);
        if (it == markers_.end())
            throw std::invalid_argument("excluded marker '" + name + "' is not a marker of the face model");
        excluded[static_cast<std::size_t>(it - markers_.begin())] = true;
    }

    DeformResult result;
    result.num_frames = nf;
    result.num_vertices = nv;
    result.vertices.assign(nf * nv * 3, 0.0f);
    result.marker_names = markers_;
    result.marker_surface.assign(nf * nm * 3, 0.0f);
    result.faces = faces_;
    result.rate = take.rate();
    result.first_frame = take.first_frame();
    result.units = take.units();
    DeformReport& report = result.report;
    report.stages = {"rigid"};
    if (quadratic) report.stages.push_back("quadratic");
    if (rbf) report.stages.push_back("rbf");
    report.frames = nf;
    report.flipped_triangles.assign(nf, 0);

    // Per region: members, their alpha, and the vertices it moves.
    struct Region {
        std::vector<int> members;
        std::vector<double> alpha;
        std::vector<int> verts;
        std::vector<double> beta;
        std::unordered_map<std::uint64_t, RbfInterpolant> rbf;  // by present-members mask
        double radius = 0.0;  // largest marker distance from the reference centroid
    };
    std::vector<Region> reg(nr);
    for (std::size_t r = 0; r < nr; ++r) {
        RegionReport rr;
        rr.name = regions_.regions[r];
        for (std::size_t k = 0; k < nm; ++k) {
            const double a = marker_weights_(static_cast<Eigen::Index>(k), static_cast<Eigen::Index>(r));
            if (a > 0.0) {
                reg[r].members.push_back(static_cast<int>(k));
                reg[r].alpha.push_back(a);
                rr.markers.push_back(markers_[k]);
            }
        }
        if (reg[r].members.size() > 64) throw std::invalid_argument("region '" + rr.name + "' has over 64 markers");
        Eigen::Vector3d centre = Eigen::Vector3d::Zero();
        for (int k : reg[r].members) centre += reference_.row(k).transpose() / static_cast<double>(reg[r].members.size());
        for (int k : reg[r].members) reg[r].radius = std::max(reg[r].radius, (reference_.row(k).transpose() - centre).norm());
        for (std::size_t v = 0; v < nv; ++v) {
            const double b = vertex_weights_(static_cast<Eigen::Index>(v), static_cast<Eigen::Index>(r));
            if (b > 0.0) {
                reg[r].verts.push_back(static_cast<int>(v));
                reg[r].beta.push_back(b);
            }
        }
        rr.status.reserve(nf);
        report.regions.push_back(std::move(rr));
    }
    std::vector<int> head_verts;
    for (std::size_t v = 0; v < nv; ++v)
        if (vertex_weights_(static_cast<Eigen::Index>(v), static_cast<Eigen::Index>(nr)) > 0.0)
            head_verts.push_back(static_cast<int>(v));

    // Reference normals, for counting flips.
    std::vector<Eigen::Vector3d> ref_normals;
    if (options.count_flipped) {
        ref_normals.resize(static_cast<std::size_t>(faces_.rows()));
        for (Eigen::Index t = 0; t < faces_.rows(); ++t)
            ref_normals[static_cast<std::size_t>(t)] =
                    (vertices_.row(faces_(t, 1)) - vertices_.row(faces_(t, 0)))
                            .cross(vertices_.row(faces_(t, 2)) - vertices_.row(faces_(t, 0)))
                            .transpose();
    }

    std::vector<QuadraticDeformation> previous(nr);
    std::vector<bool> has_previous(nr, false);
    RigidTransform head;
    ProgressTicker ticker(progress, "deform", nf);
    RowMatrixX3d acc(static_cast<Eigen::Index>(nv), 3);
    for (std::size_t f = 0; f < nf; ++f) {
        std::vector<bool> present(nm);
        for (std::size_t k = 0; k < nm; ++k) present[k] = !excluded[k] && take.at(f, take_index[k]).allFinite();
        // The head's rigid motion (kept from the last frame when too few markers).
        {
            std::vector<int> use;
            for (int k : head_) if (present[static_cast<std::size_t>(k)]) use.push_back(k);
            if (use.size() >= 3) {
                RowMatrixX3d src(static_cast<Eigen::Index>(use.size()), 3), dst(src.rows(), 3);
                for (std::size_t i = 0; i < use.size(); ++i) {
                    src.row(static_cast<Eigen::Index>(i)) = reference_.row(use[i]);
                    dst.row(static_cast<Eigen::Index>(i)) = take.at(f, take_index[static_cast<std::size_t>(use[i])]).transpose();
                }
                head = horn_fit(src, dst);
            }
        }
        acc.setZero();
        for (int v : head_verts)
            acc.row(v) += vertex_weights_(v, static_cast<Eigen::Index>(nr)) *
                          head.apply(vertices_.row(v).transpose()).transpose();
        for (std::size_t r = 0; r < nr; ++r) {
            Region& R = reg[r];
            RegionReport& rr = report.regions[r];
            std::vector<int> use;
            std::vector<double> w;
            std::uint64_t mask = 0;
            for (std::size_t i = 0; i < R.members.size(); ++i)
                if (present[static_cast<std::size_t>(R.members[i])]) {
                    use.push_back(R.members[i]);
                    w.push_back(R.alpha[i]);
                    mask |= std::uint64_t{1} << i;
                }
            QuadraticDeformation def;
            std::optional<Eigen::MatrixX3d> coef;
            const RbfInterpolant* interp = nullptr;
            double rms = 0.0;
            if (use.size() < 3) {
                def = as_deformation(head);
                rr.status.push_back("FALLBACK");
                rr.iterations.push_back(0);
                rr.final_cost.push_back(0.0);
                ++rr.fallback_frames;
                has_previous[r] = false;
            } else {
                RowMatrixX3d src(static_cast<Eigen::Index>(use.size()), 3), dst(src.rows(), 3);
                for (std::size_t i = 0; i < use.size(); ++i) {
                    src.row(static_cast<Eigen::Index>(i)) = reference_.row(use[i]);
                    dst.row(static_cast<Eigen::Index>(i)) = take.at(f, take_index[static_cast<std::size_t>(use[i])]).transpose();
                }
                const Eigen::VectorXd wv = Eigen::Map<const Eigen::VectorXd>(w.data(), static_cast<Eigen::Index>(w.size()));
                const int n = static_cast<int>(use.size());
                if (quadratic && n >= options.min_markers_affine) {
                    QuadraticFitOptions qo = options.quadratic;
                    qo.fit_quadratic = qo.fit_quadratic && n >= options.min_markers_quadratic;
                    QuadraticDeformation* warm = options.warm_start && has_previous[r] ? &previous[r] : nullptr;
                    if (warm && !qo.fit_quadratic) warm->quadratic.setZero();
                    const QuadraticFitResult fit = fit_quadratic(src, dst, wv, warm, qo);
                    def = fit.deformation;
                    rr.status.push_back(fit.summary.status);
                    rr.iterations.push_back(fit.summary.iterations);
                    rr.final_cost.push_back(fit.summary.final_cost);
                    if (fit.summary.status != "CONVERGENCE") ++rr.not_converged;
                    previous[r] = def;
                    has_previous[r] = true;
                } else {
                    def = as_deformation(horn_fit(src, dst, wv));
                    def.centroid = src.colwise().mean().transpose();
                    rr.status.push_back("RIGID");
                    rr.iterations.push_back(0);
                    rr.final_cost.push_back(0.0);
                }
                RowMatrixX3d resid(src.rows(), 3);
                for (Eigen::Index i = 0; i < src.rows(); ++i)
                    resid.row(i) = (def.rigid.rotation.transpose() *
                                    (dst.row(i).transpose() - def.apply(src.row(i).transpose())))
                                           .transpose();
                rms = std::sqrt(resid.squaredNorm() / static_cast<double>(src.rows()));
                if (rbf) {
                    auto it = R.rbf.find(mask);
                    if (it == R.rbf.end()) {
                        const double smoothing = options.rbf_smoothing * R.radius;
                        std::optional<RbfInterpolant> made;
                        if (options.rbf_affine && src.rows() >= 4) {
                            try {
                                made.emplace(src, true, smoothing);
                            } catch (const std::invalid_argument&) {
                            }
                        }
                        if (!made) made.emplace(src, false, smoothing);
                        it = R.rbf.emplace(mask, std::move(*made)).first;
                    }
                    interp = &it->second;
                    coef = interp->solve(resid);
                }
            }
            rr.rms_residual.push_back(rms);
            // The region's map at its vertices.
            RowMatrixX3d pts(static_cast<Eigen::Index>(R.verts.size()), 3);
            for (std::size_t i = 0; i < R.verts.size(); ++i) pts.row(static_cast<Eigen::Index>(i)) = vertices_.row(R.verts[i]);
            // The non-rigid part at u clamped to the region's extent.
            const double limit = options.extrapolation_radius > 0.0 ? options.extrapolation_radius * R.radius : kInf;
            RowMatrixX3d clamped(pts.rows(), 3);
            for (Eigen::Index i = 0; i < pts.rows(); ++i) {
                const Eigen::Vector3d u = pts.row(i).transpose() - def.centroid;
                const double n = u.norm();
                clamped.row(i) = (def.centroid + (n > limit ? u * (limit / n) : u)).transpose();
            }
            RowMatrixX3d extra;
            if (coef) extra = interp->evaluate(clamped, *coef);
            for (std::size_t i = 0; i < R.verts.size(); ++i) {
                const auto ii = static_cast<Eigen::Index>(i);
                const Eigen::Vector3d q = pts.row(ii).transpose(), qc = clamped.row(ii).transpose();
                // R (q + D(q_c) + rbf(q_c)) + t, with D the linear + quadratic displacement.
                Eigen::Vector3d local = q + (def.rigid.rotation.transpose() * (def.apply(qc) - def.rigid.translation) - qc);
                if (coef) local += extra.row(ii).transpose();
                acc.row(R.verts[i]) += R.beta[i] * def.rigid.apply(local).transpose();
            }
        }
        float* out = &result.vertices[f * nv * 3];
        for (std::size_t v = 0; v < nv; ++v)
            for (int c = 0; c < 3; ++c) out[v * 3 + static_cast<std::size_t>(c)] = static_cast<float>(acc(static_cast<Eigen::Index>(v), c));
        for (std::size_t k = 0; k < nm; ++k) {
            const Eigen::Vector3d s = on_triangle(acc, faces_, bound_[k].triangle, bound_[k].barycentric);
            for (int c = 0; c < 3; ++c) result.marker_surface[(f * nm + k) * 3 + static_cast<std::size_t>(c)] = static_cast<float>(s(c));
        }
        if (options.count_flipped) {
            int flipped = 0;
            for (Eigen::Index t = 0; t < faces_.rows(); ++t) {
                const Eigen::Vector3d n = (acc.row(faces_(t, 1)) - acc.row(faces_(t, 0)))
                                                  .cross(acc.row(faces_(t, 2)) - acc.row(faces_(t, 0)))
                                                  .transpose();
                if (n.dot(ref_normals[static_cast<std::size_t>(t)]) < 0.0) ++flipped;
            }
            report.flipped_triangles[f] = flipped;
            if (flipped) ++report.frames_with_flips;
        }
        ticker.tick(f);
    }
    for (auto& rr : report.regions) {
        double sum = 0.0;
        for (std::size_t f = 0; f < nf; ++f) {
            sum += rr.rms_residual[f];
            if (rr.rms_residual[f] > rr.max_rms_residual || rr.worst_frame < 0) {
                rr.max_rms_residual = rr.rms_residual[f];
                rr.worst_frame = static_cast<long>(f);
            }
            rr.max_final_cost = std::max(rr.max_final_cost, rr.final_cost[f]);
            rr.max_iterations = std::max(rr.max_iterations, rr.iterations[f]);
        }
        rr.mean_rms_residual = nf ? sum / static_cast<double>(nf) : 0.0;
    }
    report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return result;
}

}  // namespace facecap_pcl
