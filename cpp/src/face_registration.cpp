// SPDX-License-Identifier: MIT
// facecap_pcl: registering a face mesh to the markers (snap and warp) and its geodesic weights.
#include "detail/face_registration.h"

#include <pcl/point_types.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <queue>
#include <stdexcept>

#include "detail/kdtree.h"

namespace facecap_pcl {
namespace detail {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

using Adjacency = std::vector<std::vector<std::pair<int, double>>>;  // vertex -> (neighbour, edge length)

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

double smoothstep(double x) {
    x = std::clamp(x, 0.0, 1.0);
    return x * x * (3.0 - 2.0 * x);
}

// Dijkstra over the mesh edges from a surface point (seeded at its triangle's corners).
std::vector<double> geodesic_from(const Adjacency& adj, const RowMatrixX3d& verts, const Triangles& faces,
                                  const SurfacePoint& s) {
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

// Each edge twice, once from either end, in the order of the faces.
Adjacency mesh_adjacency(const RowMatrixX3d& vertices, const Triangles& faces) {
    Adjacency adj(static_cast<std::size_t>(vertices.rows()));
    for (Eigen::Index t = 0; t < faces.rows(); ++t)
        for (int i = 0; i < 3; ++i) {
            const int a = faces(t, i), b = faces(t, (i + 1) % 3);
            const double len = (vertices.row(a) - vertices.row(b)).norm();
            adj[static_cast<std::size_t>(a)].push_back({b, len});
            adj[static_cast<std::size_t>(b)].push_back({a, len});
        }
    return adj;
}

// Vertex -> the faces around it, in face order.
std::vector<std::vector<int>> faces_around_vertices(const Triangles& faces, Eigen::Index nv) {
    std::vector<std::vector<int>> vertex_faces(static_cast<std::size_t>(nv));
    for (Eigen::Index t = 0; t < faces.rows(); ++t)
        for (int i = 0; i < 3; ++i) vertex_faces[static_cast<std::size_t>(faces(t, i))].push_back(static_cast<int>(t));
    return vertex_faces;
}

// The mesh as snapping sees it in one pass: its vertices, faces and a
// k-d tree over the vertices.
struct SnapSurface {
    const RowMatrixX3d& vertices;
    const Triangles& faces;
    const std::vector<std::vector<int>>& vertex_faces;
    const KdTree& tree;
};

void set_tree_points(KdTree& tree, const RowMatrixX3d& vertices) {
    const Eigen::Index nv = vertices.rows();
    pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
    cloud->resize(static_cast<std::size_t>(nv));
    for (Eigen::Index v = 0; v < nv; ++v)
        (*cloud)[static_cast<std::size_t>(v)] =
                pcl::PointXYZ(static_cast<float>(vertices(v, 0)), static_cast<float>(vertices(v, 1)),
                              static_cast<float>(vertices(v, 2)));
    tree.set_points(cloud);
}

// A corresponded marker binds to its vertex, as a corner of the first face
// around it.
void snap_to_vertex(const SnapSurface& mesh, int vertex, const std::string& marker, SurfacePoint& s) {
    const auto& around = mesh.vertex_faces[static_cast<std::size_t>(vertex)];
    if (around.empty())
        throw std::invalid_argument("correspondence '" + marker + "' names vertex " + std::to_string(vertex) +
                                    ", which is in no face");
    s.triangle = around.front();
    for (int i = 0; i < 3; ++i) s.barycentric(i) = mesh.faces(s.triangle, i) == vertex ? 1.0 : 0.0;
}

// Any other marker binds to the closest point of the triangles around its
// nearest vertices; `idx` and `d2` hold the candidates.
void snap_to_surface(const SnapSurface& mesh, const Eigen::Vector3d& q, const std::string& marker, int candidates,
                     std::vector<int>& idx, std::vector<float>& d2, SurfacePoint& s) {
    const pcl::PointXYZ query(static_cast<float>(q.x()), static_cast<float>(q.y()), static_cast<float>(q.z()));
    const int found = mesh.tree.nearest_k_search(query, candidates, idx, d2);
    for (int c = 0; c < found; ++c)
        for (int t : mesh.vertex_faces[static_cast<std::size_t>(idx[static_cast<std::size_t>(c)])]) {
            const Eigen::Vector3d a = mesh.vertices.row(mesh.faces(t, 0)).transpose(),
                                  b = mesh.vertices.row(mesh.faces(t, 1)).transpose(),
                                  cc = mesh.vertices.row(mesh.faces(t, 2)).transpose();
            const Eigen::Vector3d bary = closest_barycentric(q, a, b, cc);
            const double d = (bary(0) * a + bary(1) * b + bary(2) * cc - q).norm();
            if (d < s.distance) {
                s.distance = d;
                s.triangle = t;
                s.barycentric = bary;
            }
        }
    if (s.triangle < 0) throw std::invalid_argument("marker '" + marker + "' found no mesh face");
}

// One snap pass: every marker bound to the surface as it is now.
void snap_markers(const SnapSurface& mesh, const RowMatrixX3d& reference, const std::vector<std::string>& markers,
                  const std::map<std::size_t, int>& bound_vertex, std::vector<SurfacePoint>& bound) {
    const Eigen::Index nv = mesh.vertices.rows();
    const int candidates = static_cast<int>(std::min<Eigen::Index>(32, nv));
    std::vector<int> idx(static_cast<std::size_t>(candidates));
    std::vector<float> d2(static_cast<std::size_t>(candidates));
    for (std::size_t k = 0; k < bound.size(); ++k) {
        const Eigen::Vector3d q = reference.row(static_cast<Eigen::Index>(k)).transpose();
        SurfacePoint& s = bound[k];
        s = SurfacePoint();
        s.distance = kInf;
        const auto bv = bound_vertex.find(k);
        if (bv != bound_vertex.end())
            snap_to_vertex(mesh, bv->second, markers[k], s);
        else
            snap_to_surface(mesh, q, markers[k], candidates, idx, d2, s);
        s.position = on_triangle(mesh.vertices, mesh.faces, s.triangle, s.barycentric);
    }
}

// Warps the mesh (RBF of the marker-to-surface offsets) so that the surface
// passes through the markers.
void warp_to_markers(RowMatrixX3d& vertices, const RowMatrixX3d& reference, const std::vector<SurfacePoint>& bound) {
    const std::size_t nm = bound.size();
    RowMatrixX3d centers(static_cast<Eigen::Index>(nm), 3), offsets(static_cast<Eigen::Index>(nm), 3);
    for (std::size_t k = 0; k < nm; ++k) {
        centers.row(static_cast<Eigen::Index>(k)) = bound[k].position.transpose();
        offsets.row(static_cast<Eigen::Index>(k)) =
                reference.row(static_cast<Eigen::Index>(k)) - bound[k].position.transpose();
    }
    if (offsets.cwiseAbs().maxCoeff() > 0.0) {
        std::optional<RbfInterpolant> warp;
        try {
            warp.emplace(centers, true);
        } catch (const std::invalid_argument&) {
            warp.emplace(centers, false);
        }
        vertices += warp->evaluate(vertices, warp->solve(offsets));
    }
}

}  // namespace

void check_face_mesh(const Eigen::Ref<const RowMatrixX3d>& vertices, const Triangles& faces) {
    const Eigen::Index nv = vertices.rows();
    if (nv < 3 || faces.rows() < 1) throw std::invalid_argument("the mesh needs at least 3 vertices and 1 face");
    if (!vertices.allFinite()) {
        for (Eigen::Index v = 0; v < nv; ++v)
            if (!vertices.row(v).allFinite())
                throw std::invalid_argument("mesh vertex " + std::to_string(v) + " is not finite");
    }
    for (Eigen::Index t = 0; t < faces.rows(); ++t) {
        for (int i = 0; i < 3; ++i)
            if (faces(t, i) < 0 || faces(t, i) >= nv)
                throw std::invalid_argument("mesh face " + std::to_string(t) + " uses vertex " +
                                            std::to_string(faces(t, i)) + ", out of range [0, " + std::to_string(nv) +
                                            ")");
        if (faces(t, 0) == faces(t, 1) || faces(t, 1) == faces(t, 2) || faces(t, 0) == faces(t, 2))
            throw std::invalid_argument("mesh face " + std::to_string(t) + " repeats a vertex");
    }
}

Correspondences gather_correspondences(const Eigen::Ref<const RowMatrixX3d>& vertices,
                                       const std::vector<std::string>& markers, const RowMatrixX3d& reference,
                                       const std::map<std::string, int>& correspondences) {
    if (correspondences.size() < 3)
        throw std::invalid_argument("registration needs at least 3 marker-to-vertex correspondences, got " +
                                    std::to_string(correspondences.size()));
    const Eigen::Index nv = vertices.rows();
    Correspondences out;
    out.mesh.resize(static_cast<Eigen::Index>(correspondences.size()), 3);
    out.markers.resize(out.mesh.rows(), 3);
    Eigen::Index row = 0;
    for (const auto& [name, v] : correspondences) {
        const auto it = std::find(markers.begin(), markers.end(), name);
        if (it == markers.end())
            throw std::invalid_argument("correspondence marker '" + name + "' is not a marker of the face model");
        if (v < 0 || v >= nv)
            throw std::invalid_argument("correspondence '" + name + "' names vertex " + std::to_string(v) +
                                        ", out of range [0, " + std::to_string(nv) + ")");
        const auto k = static_cast<std::size_t>(it - markers.begin());
        out.mesh.row(row) = vertices.row(v);
        out.markers.row(row) = reference.row(static_cast<Eigen::Index>(k));
        out.bound_vertex[k] = v;
        ++row;
    }
    return out;
}

std::vector<SurfacePoint> snap_and_warp(RowMatrixX3d& vertices, const Triangles& faces, const RowMatrixX3d& reference,
                                        const std::vector<std::string>& markers,
                                        const std::map<std::size_t, int>& bound_vertex, bool warp) {
    const std::size_t nm = markers.size();
    const std::vector<std::vector<int>> vertex_faces = faces_around_vertices(faces, vertices.rows());
    std::vector<SurfacePoint> bound(nm);
    // Each warp moves the surface, so the markers are snapped again to what
    // it became.
    const int passes = warp ? 3 : 1;
    for (int pass = 0; pass < passes; ++pass) {
        KdTree tree;
        set_tree_points(tree, vertices);
        snap_markers(SnapSurface{vertices, faces, vertex_faces, tree}, reference, markers, bound_vertex, bound);
        if (warp) warp_to_markers(vertices, reference, bound);
    }
    for (std::size_t k = 0; k < nm; ++k) {
        bound[k].position = on_triangle(vertices, faces, bound[k].triangle, bound[k].barycentric);
        bound[k].distance = (bound[k].position - reference.row(static_cast<Eigen::Index>(k)).transpose()).norm();
    }
    return bound;
}

std::vector<std::vector<double>> marker_geodesics(const RowMatrixX3d& vertices, const Triangles& faces,
                                                  const std::vector<SurfacePoint>& bound) {
    const Adjacency adj = mesh_adjacency(vertices, faces);
    std::vector<std::vector<double>> geo(bound.size());
    for (std::size_t k = 0; k < bound.size(); ++k) geo[k] = geodesic_from(adj, vertices, faces, bound[k]);
    return geo;
}

double marker_spacing(const std::vector<std::vector<double>>& geo, const std::vector<SurfacePoint>& bound,
                      const Triangles& faces) {
    const std::size_t nm = bound.size();
    std::vector<double> nearest(nm, kInf);
    for (std::size_t k = 0; k < nm; ++k)
        for (std::size_t j = 0; j < nm; ++j) {
            if (j == k) continue;
            double d = 0.0;
            for (int i = 0; i < 3; ++i)
                d += bound[j].barycentric(i) * geo[k][static_cast<std::size_t>(faces(bound[j].triangle, i))];
            nearest[k] = std::min(nearest[k], d);
        }
    std::vector<double> sorted = nearest;
    std::nth_element(sorted.begin(), sorted.begin() + static_cast<long>(nm / 2), sorted.end());
    const double spacing = sorted[nm / 2];
    if (!std::isfinite(spacing) || !(spacing > 0.0))
        throw std::invalid_argument("the markers' surface points are not connected on the mesh");
    return spacing;
}

// Exact at a marker, zero beyond `support` spacings.
Eigen::MatrixXd geodesic_vertex_weights(const std::vector<std::vector<double>>& geo,
                                        const Eigen::MatrixXd& marker_weights, double spacing, Eigen::Index nv,
                                        const FaceModelOptions& options) {
    const std::size_t nm = geo.size();
    const auto nr = static_cast<std::size_t>(marker_weights.cols());
    const double h = options.support * spacing, r0 = options.fade_start * spacing, r1 = options.fade_end * spacing;
    Eigen::MatrixXd weights = Eigen::MatrixXd::Zero(nv, static_cast<Eigen::Index>(nr + 1));
    for (Eigen::Index v = 0; v < nv; ++v) {
        Eigen::VectorXd acc = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(nr));
        double total = 0.0, dmin = kInf;
        for (std::size_t k = 0; k < nm; ++k) {
            const double d = geo[k][static_cast<std::size_t>(v)];
            dmin = std::min(dmin, d);
            if (!(d < h)) continue;
            const double w = d < 1e-12 * h ? 1e24 : std::pow((h - d) / (h * d), 2);
            acc += w * marker_weights.row(static_cast<Eigen::Index>(k)).transpose();
            total += w;
        }
        const double near = r1 > r0 ? 1.0 - smoothstep((dmin - r0) / (r1 - r0)) : (dmin <= r0 ? 1.0 : 0.0);
        if (total > 0.0) weights.row(v).head(static_cast<Eigen::Index>(nr)) = near * acc.transpose() / total;
        weights(v, static_cast<Eigen::Index>(nr)) = 1.0 - weights.row(v).head(static_cast<Eigen::Index>(nr)).sum();
    }
    return weights;
}

}  // namespace detail
}  // namespace facecap_pcl
