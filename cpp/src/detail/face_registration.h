// SPDX-License-Identifier: MIT
// facecap_pcl (private): registering a face mesh to the markers (snap and warp) and its geodesic weights.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <map>
#include <string>
#include <vector>

#include "facecap_pcl/face_model.h"

namespace facecap_pcl {
namespace detail {

/// The point of triangle `t` of `faces` at barycentric weights `bary`, on
/// the vertices `verts` (#V by 3).
template <typename V>
Eigen::Vector3d on_triangle(const V& verts, const Triangles& faces, int t, const Eigen::Vector3d& bary) {
    Eigen::Vector3d x = Eigen::Vector3d::Zero();
    for (int i = 0; i < 3; ++i) x += bary(i) * verts.row(faces(t, i)).transpose();
    return x;
}

/// \throws std::invalid_argument for fewer than 3 vertices or no face, a
///         vertex that is not finite, or a face whose vertex is out of
///         range or repeated.
void check_face_mesh(const Eigen::Ref<const RowMatrixX3d>& vertices, const Triangles& faces);

/// The marker-to-vertex correspondences as point pairs for the similarity
/// fit: `mesh` (the vertices) and `markers` (their reference positions),
/// both #C by 3 in the order of the correspondence map.
struct Correspondences {
    RowMatrixX3d mesh, markers;
    std::map<std::size_t, int> bound_vertex;  ///< marker index -> its vertex
};

/// \throws std::invalid_argument for fewer than 3 correspondences, or one
///         naming a marker not in `markers` or a vertex out of range.
Correspondences gather_correspondences(const Eigen::Ref<const RowMatrixX3d>& vertices,
                                       const std::vector<std::string>& markers, const RowMatrixX3d& reference,
                                       const std::map<std::string, int>& correspondences);

/// Binds each marker (`reference`, #M by 3) to the surface of the aligned
/// mesh: a corresponded marker to its vertex, the others to the closest
/// surface point. With `warp`, three passes each warp `vertices` so that
/// the surface passes through the markers, and snap again to what it became.
/// \throws std::invalid_argument naming a marker that finds no face.
std::vector<SurfacePoint> snap_and_warp(RowMatrixX3d& vertices, const Triangles& faces, const RowMatrixX3d& reference,
                                        const std::vector<std::string>& markers,
                                        const std::map<std::size_t, int>& bound_vertex, bool warp);

/// Geodesic distances (Dijkstra over the mesh edges) from every marker's
/// surface point: #M vectors of #V.
std::vector<std::vector<double>> marker_geodesics(const RowMatrixX3d& vertices, const Triangles& faces,
                                                  const std::vector<SurfacePoint>& bound);

/// The median geodesic distance from a marker to its nearest marker.
/// \throws std::invalid_argument when the markers are not connected.
double marker_spacing(const std::vector<std::vector<double>>& geo, const std::vector<SurfacePoint>& bound,
                      const Triangles& faces);

/// Vertex weights beta, #V by (#regions + 1): compactly supported Shepard
/// weights over the markers of their region weights `marker_weights`
/// (#M by #regions), faded into the rigid head motion (the last column)
/// away from every marker.
Eigen::MatrixXd geodesic_vertex_weights(const std::vector<std::vector<double>>& geo,
                                        const Eigen::MatrixXd& marker_weights, double spacing, Eigen::Index nv,
                                        const FaceModelOptions& options);

}  // namespace detail
}  // namespace facecap_pcl
