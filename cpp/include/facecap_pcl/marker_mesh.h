// SPDX-License-Identifier: MIT
// facecap_pcl: the triangle mesh over the markers (Park 2010 §4.1, step 1).
#pragma once

#include <Eigen/Core>
#include <optional>
#include <string>
#include <vector>

#include "facecap_pcl/take.h"

namespace facecap_pcl {

/// Options for MarkerMesh::from_take.
struct MarkerMeshOptions {
    /// A boundary triangle is peeled off while its longest edge exceeds this
    /// many times the median edge length of the Delaunay triangulation.
    double max_edge_ratio = 2.2;
    /// A boundary triangle is peeled off while its smallest angle is below
    /// this (degrees): the slivers Delaunay leaves along a convex hull.
    double min_angle_deg = 12.0;
    /// A marker present in fewer frames than this cannot be placed in the
    /// reference pose: it is left out of the mesh (and reported).
    int min_present_frames = 10;
};

/// A marker that the reference pose (and so the mesh) leaves out, and why.
struct LeftOutMarker {
    std::string name;
    std::size_t present_frames = 0;  ///< frames in which it has a sample
    std::string reason;
};

/// The reference (neutral) pose of a take, over the markers that can be placed.
struct ReferencePose {
    std::vector<std::string> names;  ///< the markers placed, in take order
    RowMatrixX3d positions;          ///< #names by 3, in the take's units
    /// The take frame the pose is (-1: the robust pose of many frames).
    long frame = -1;
    std::vector<LeftOutMarker> left_out;  ///< in take order
};

/// The reference pose of `take`. Markers present in fewer than
/// options.min_present_frames frames are left out. Of the others:
///  - with `frame`: that frame's samples, and the robust pose (below),
///    rigidly aligned to them, for the markers it lacks;
///  - otherwise the first frame in which all of them are present;
///  - with no such frame, the robust pose: every frame rigidly aligned (on
///    the markers it shares with the pose) to the pose, and each marker's
///    geometric median over the frames, twice over, starting from the frame
///    with the most markers. It turns with the take: a rigid motion of the
///    whole take moves the pose the same way.
/// \throws std::invalid_argument for a frame outside the take, or when fewer
///         than 3 markers can be placed (naming the markers left out).
ReferencePose reference_pose(const Take& take, std::optional<std::size_t> frame = {},
                             const MarkerMeshOptions& options = {});

/// The reference pose of `take` from another take of the same actor (a
/// neutral or range-of-motion take of the session): reference_pose of
/// `neutral`, in `take`'s units, over the markers both have. A marker of
/// `take` that the neutral take lacks or cannot place is left out.
/// \throws std::invalid_argument when fewer than 3 markers are left.
ReferencePose neutral_pose(const Take& neutral, const Take& take, const MarkerMeshOptions& options = {});

/// #T by 3 marker indices (counter-clockwise seen from outside the face).
using Triangles = Eigen::Matrix<int, Eigen::Dynamic, 3, Eigen::RowMajor>;

/// A triangle mesh over the markers of a reference (neutral) pose.
/// Neighbors of marker i are the markers joined to i by a mesh edge.
class MarkerMesh {
public:
    MarkerMesh() = default;

    /// A mesh from explicit triangles. `reference` is #M by 3 (no NaN).
    /// \throws std::invalid_argument for an index out of range, a repeated
    ///         vertex in a triangle, a NaN in the reference or a name clash.
    MarkerMesh(std::vector<std::string> names, RowMatrixX3d reference, Triangles triangles, long reference_frame = -1);

    /// Triangulates the reference pose of `take` (reference_pose: the given
    /// frame, by default the first frame in which every marker that can be
    /// placed is present, or the robust pose of many frames). Markers that
    /// cannot be placed are left out (left_out()).
    /// The markers are projected onto their least-squares plane, triangulated
    /// by Delaunay (Qhull), long and sliver boundary triangles are peeled off,
    /// and the triangles are oriented with their normals out of the face.
    /// \throws std::invalid_argument for fewer than 3 markers that can be
    ///         placed, or collinear markers.
    static MarkerMesh from_take(const Take& take, std::optional<std::size_t> reference_frame = {},
                                const MarkerMeshOptions& options = {});
    /// Triangulates a reference pose (see from_take).
    static MarkerMesh from_pose(const ReferencePose& pose, const MarkerMeshOptions& options = {});

    /// Reads a topology file: one triangle per line as three marker names
    /// (separated by spaces, tabs or commas); '#' starts a comment. Reference
    /// positions come from `take` (reference_pose); a triangle may not name
    /// a marker that cannot be placed.
    /// \throws IoError / FormatError naming the file and line (unknown marker,
    ///         wrong field count).
    static MarkerMesh load(const std::string& path, const Take& take, std::optional<std::size_t> reference_frame = {});

    /// Writes the topology (atomically) as triangles of marker names.
    void save(const std::string& path) const;

    std::size_t num_markers() const { return names_.size(); }
    const std::vector<std::string>& names() const { return names_; }
    const RowMatrixX3d& reference() const { return reference_; }
    const Triangles& triangles() const { return triangles_; }
    /// The take frame the reference came from (-1 when given explicitly or
    /// the robust pose of many frames).
    long reference_frame() const { return reference_frame_; }
    /// The take's markers that the mesh leaves out, and why (from_take).
    const std::vector<LeftOutMarker>& left_out() const { return left_out_; }

    /// Sorted 1-ring neighbors of marker i.
    const std::vector<int>& neighbors(std::size_t i) const;
    /// Triangles incident to marker i (indices into triangles()).
    const std::vector<int>& incident_triangles(std::size_t i) const { return incident_.at(i); }
    /// The mean length of the mesh's edges in the reference pose.
    double mean_edge_length() const { return mean_edge_length_; }
    /// Each undirected edge once, as (i, j) with i < j.
    const std::vector<std::pair<int, int>>& edges() const { return edges_; }
    /// True when marker i lies on the mesh boundary.
    bool on_boundary(std::size_t i) const { return boundary_.at(i); }

private:
    void build_adjacency();

    std::vector<std::string> names_;
    RowMatrixX3d reference_;
    Triangles triangles_;
    long reference_frame_ = -1;
    std::vector<LeftOutMarker> left_out_;
    std::vector<std::vector<int>> neighbors_;
    std::vector<std::vector<int>> incident_;
    std::vector<std::pair<int, int>> edges_;
    std::vector<bool> boundary_;
    double mean_edge_length_ = 0.0;
};

/// The first frame in which every marker is present, or nullopt.
std::optional<std::size_t> first_complete_frame(const Take& take);
/// The first frame in which every one of `markers` (take columns) is present.
std::optional<std::size_t> first_complete_frame(const Take& take, const std::vector<int>& markers);

/// Maps the mesh's markers to columns of `take` by name.
/// \throws std::invalid_argument naming a mesh marker the take lacks.
std::vector<int> mesh_to_take_columns(const MarkerMesh& mesh, const Take& take);

}  // namespace facecap_pcl
