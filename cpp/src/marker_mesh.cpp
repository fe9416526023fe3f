// SPDX-License-Identifier: MIT
// facecap_pcl: marker mesh by Delaunay triangulation of the reference pose.
#include "facecap_pcl/marker_mesh.h"

extern "C" {
#include <libqhull_r/qhull_ra.h>
}

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <map>
#include <numeric>
#include <set>
#include <stdexcept>
#include <unordered_map>

#include "detail/atomic_file.h"
#include "detail/text_table.h"
#include "facecap_pcl/errors.h"

namespace facecap_pcl {
namespace {

// 2-D Delaunay triangulation of `uv` (#N by 2) through Qhull (reentrant API).
std::vector<std::array<int, 3>> delaunay_2d(const Eigen::MatrixX2d& uv) {
    std::vector<coordT> pts(static_cast<std::size_t>(uv.rows()) * 2);
    for (Eigen::Index i = 0; i < uv.rows(); ++i) {
        pts[2 * i] = uv(i, 0);
        pts[2 * i + 1] = uv(i, 1);
    }
    qhT qh_storage;
    qhT* qh = &qh_storage;
    FILE* err = std::tmpfile();
    qh_zero(qh, err);
    char flags[] = "qhull d Qt Qbb Qc Qz Q12";
    const int code = qh_new_qhull(qh, 2, static_cast<int>(uv.rows()), pts.data(), False, flags, nullptr, err);
    std::vector<std::array<int, 3>> tris;
    if (code == 0) {
        facetT* facet;
        FORALLfacets {
            if (facet->upperdelaunay) continue;
            std::array<int, 3> t{};
            int k = 0;
            vertexT *vertex, **vertexp;
            FOREACHvertex_(facet->vertices) {
                if (k < 3) t[k] = qh_pointid(qh, vertex->point);
                ++k;
            }
            if (k == 3 && t[0] >= 0 && t[1] >= 0 && t[2] >= 0 && t[0] < uv.rows() && t[1] < uv.rows() &&
                t[2] < uv.rows())
                tris.push_back(t);
        }
    }
    qh_freeqhull(qh, !qh_ALL);
    int curlong = 0, totlong = 0;
    qh_memfreeshort(qh, &curlong, &totlong);
    if (err) std::fclose(err);
    if (code != 0)
        throw std::invalid_argument(
                "Delaunay triangulation of the reference pose failed "
                "(markers collinear or coincident?)");
    return tris;
}

double min_angle_deg(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
    auto angle = [](const Eigen::Vector3d& p, const Eigen::Vector3d& q, const Eigen::Vector3d& r) {
        const Eigen::Vector3d u = (q - p).normalized(), v = (r - p).normalized();
        return std::acos(std::clamp(u.dot(v), -1.0, 1.0));
    };
    const double m = std::min({angle(a, b, c), angle(b, c, a), angle(c, a, b)});
    return m * 180.0 / M_PI;
}

}  // namespace

std::optional<std::size_t> first_complete_frame(const Take& take) {
    std::vector<int> all(take.num_markers());
    std::iota(all.begin(), all.end(), 0);
    return first_complete_frame(take, all);
}

std::vector<int> mesh_to_take_columns(const MarkerMesh& mesh, const Take& take) {
    std::vector<int> cols(mesh.num_markers());
    for (std::size_t i = 0; i < mesh.num_markers(); ++i) {
        if (!take.has_marker(mesh.names()[i]))
            throw std::invalid_argument("the mesh names marker '" + mesh.names()[i] +
                                        "', which the take does not have");
        cols[i] = static_cast<int>(take.marker_index(mesh.names()[i]));
    }
    return cols;
}

MarkerMesh::MarkerMesh(std::vector<std::string> names, RowMatrixX3d reference, Triangles triangles,
                       long reference_frame)
    : names_(std::move(names)),
      reference_(std::move(reference)),
      triangles_(std::move(triangles)),
      reference_frame_(reference_frame) {
    if (static_cast<std::size_t>(reference_.rows()) != names_.size())
        throw std::invalid_argument("reference has " + std::to_string(reference_.rows()) + " rows for " +
                                    std::to_string(names_.size()) + " markers");
    std::set<std::string> seen;
    for (const auto& n : names_)
        if (!seen.insert(n).second) throw std::invalid_argument("duplicate marker name '" + n + "'");
    for (Eigen::Index i = 0; i < reference_.rows(); ++i)
        if (!reference_.row(i).allFinite())
            throw std::invalid_argument("reference position of marker '" + names_[i] + "' is not finite");
    const int m = static_cast<int>(names_.size());
    for (Eigen::Index t = 0; t < triangles_.rows(); ++t) {
        for (int c = 0; c < 3; ++c)
            if (triangles_(t, c) < 0 || triangles_(t, c) >= m)
                throw std::invalid_argument("triangle " + std::to_string(t) + " has marker index " +
                                            std::to_string(triangles_(t, c)) + " outside 0.." + std::to_string(m - 1));
        if (triangles_(t, 0) == triangles_(t, 1) || triangles_(t, 1) == triangles_(t, 2) ||
            triangles_(t, 0) == triangles_(t, 2))
            throw std::invalid_argument("triangle " + std::to_string(t) + " repeats a marker");
    }
    // A repeated triangle would count its edges twice, so a boundary edge
    // would pass for an interior one.
    std::map<std::array<int, 3>, Eigen::Index> seen_triangles;
    for (Eigen::Index t = 0; t < triangles_.rows(); ++t) {
        std::array<int, 3> key{triangles_(t, 0), triangles_(t, 1), triangles_(t, 2)};
        std::sort(key.begin(), key.end());
        const auto [it, fresh] = seen_triangles.emplace(key, t);
        if (!fresh)
            throw std::invalid_argument("triangle " + std::to_string(t) + " (" + names_[key[0]] + " " + names_[key[1]] +
                                        " " + names_[key[2]] + ") repeats triangle " + std::to_string(it->second));
    }
    build_adjacency();
}

void MarkerMesh::build_adjacency() {
    const std::size_t m = names_.size();
    neighbors_.assign(m, {});
    incident_.assign(m, {});
    boundary_.assign(m, false);
    std::map<std::pair<int, int>, int> edge_use;
    for (Eigen::Index t = 0; t < triangles_.rows(); ++t)
        for (int c = 0; c < 3; ++c) {
            const int a = triangles_(t, c), b = triangles_(t, (c + 1) % 3);
            incident_[a].push_back(static_cast<int>(t));
            ++edge_use[{std::min(a, b), std::max(a, b)}];
        }
    edges_.clear();
    double total = 0.0;
    for (const auto& [e, uses] : edge_use) {
        edges_.push_back(e);
        neighbors_[e.first].push_back(e.second);
        neighbors_[e.second].push_back(e.first);
        total += (reference_.row(e.first) - reference_.row(e.second)).norm();
        if (uses == 1) boundary_[e.first] = boundary_[e.second] = true;
    }
    for (auto& n : neighbors_) std::sort(n.begin(), n.end());
    mean_edge_length_ = edges_.empty() ? 0.0 : total / static_cast<double>(edges_.size());
}

const std::vector<int>& MarkerMesh::neighbors(std::size_t i) const {
    if (i >= neighbors_.size())
        throw std::out_of_range("no marker " + std::to_string(i) + " in the mesh (" +
                                std::to_string(neighbors_.size()) + " markers)");
    return neighbors_[i];
}

MarkerMesh MarkerMesh::from_take(const Take& take, std::optional<std::size_t> reference_frame,
                                 const MarkerMeshOptions& options) {
    if (take.num_markers() < 3)
        throw std::invalid_argument("a marker mesh needs at least 3 markers, the take has " +
                                    std::to_string(take.num_markers()));
    check_coordinates(take, "marker mesh");
    return from_pose(reference_pose(take, reference_frame, options), options);
}

MarkerMesh MarkerMesh::from_pose(const ReferencePose& pose, const MarkerMeshOptions& options) {
    const RowMatrixX3d& p_take = pose.positions;
    // Work in the order of the marker names, not of the take's columns: Qhull
    // settles near-cocircular quads (and the peeling settles ties) by input
    // order, and the mesh must not depend on how the columns are ordered.
    std::vector<int> order(static_cast<std::size_t>(p_take.rows()));
    std::iota(order.begin(), order.end(), 0);
    std::sort(order.begin(), order.end(), [&](int a, int b) { return pose.names[a] < pose.names[b]; });
    RowMatrixX3d p(p_take.rows(), 3);
    for (Eigen::Index k = 0; k < p.rows(); ++k) p.row(k) = p_take.row(order[static_cast<std::size_t>(k)]);
    const Eigen::RowVector3d centroid = p.colwise().mean();
    const RowMatrixX3d c = p.rowwise() - centroid;
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(c.transpose() * c);
    const Eigen::Vector3d ev = eig.eigenvalues();  // ascending
    if (!(ev(1) > 1e-12 * std::max(ev(2), 1e-300)))
        throw std::invalid_argument(
                "the reference markers are collinear (or coincident); "
                "they cannot be triangulated");
    const Eigen::Vector3d e_u = eig.eigenvectors().col(2), e_v = eig.eigenvectors().col(1);
    Eigen::Vector3d normal = eig.eigenvectors().col(0);
    Eigen::MatrixX2d uv(p.rows(), 2);
    uv.col(0) = c * e_u;
    uv.col(1) = c * e_v;
    // Out of the face: a face bulges toward the viewer, so the height over the
    // plane, fitted as a quadratic of (u, v), is concave along the outward normal.
    Eigen::MatrixXd a(p.rows(), 6);
    for (Eigen::Index i = 0; i < p.rows(); ++i) {
        const double u = uv(i, 0), v = uv(i, 1);
        a.row(i) << u * u, u * v, v * v, u, v, 1.0;
    }
    const Eigen::VectorXd h = c * normal;
    if (p.rows() >= 6) {
        const Eigen::VectorXd q = a.colPivHouseholderQr().solve(h);
        if (q(0) + q(2) > 0.0) normal = -normal;
    }
    std::vector<std::array<int, 3>> tris = delaunay_2d(uv);
    if (tris.empty()) throw std::invalid_argument("the reference markers give no triangle (collinear?)");
    auto pt = [&](int i) { return Eigen::Vector3d(p.row(i).transpose()); };
    std::vector<double> lengths;
    for (const auto& t : tris)
        for (int k = 0; k < 3; ++k) lengths.push_back((pt(t[k]) - pt(t[(k + 1) % 3])).norm());
    std::nth_element(lengths.begin(), lengths.begin() + lengths.size() / 2, lengths.end());
    const double median = lengths[lengths.size() / 2];
    // Peel bad boundary triangles, keeping every marker on at least one triangle.
    std::vector<bool> alive(tris.size(), true);
    for (bool changed = true; changed;) {
        changed = false;
        std::map<std::pair<int, int>, int> use;
        std::vector<int> per_vertex(p.rows(), 0);
        for (std::size_t t = 0; t < tris.size(); ++t) {
            if (!alive[t]) continue;
            for (int k = 0; k < 3; ++k) {
                const int a0 = tris[t][k], b0 = tris[t][(k + 1) % 3];
                ++use[{std::min(a0, b0), std::max(a0, b0)}];
                ++per_vertex[a0];
            }
        }
        int worst = -1;
        double worst_badness = 1.0;
        for (std::size_t t = 0; t < tris.size(); ++t) {
            if (!alive[t]) continue;
            bool on_boundary = false;
            double longest = 0.0;
            for (int k = 0; k < 3; ++k) {
                const int a0 = tris[t][k], b0 = tris[t][(k + 1) % 3];
                on_boundary |= use[{std::min(a0, b0), std::max(a0, b0)}] == 1;
                longest = std::max(longest, (pt(a0) - pt(b0)).norm());
            }
            if (!on_boundary) continue;
            if (per_vertex[tris[t][0]] < 2 || per_vertex[tris[t][1]] < 2 || per_vertex[tris[t][2]] < 2) continue;
            const double angle = min_angle_deg(pt(tris[t][0]), pt(tris[t][1]), pt(tris[t][2]));
            const double badness = std::max(longest / (options.max_edge_ratio * median),
                                            options.min_angle_deg / std::max(angle, 1e-9));
            if (badness > worst_badness) worst = static_cast<int>(t), worst_badness = badness;
        }
        if (worst >= 0) {
            alive[worst] = false;
            changed = true;
        }
    }
    std::vector<std::array<int, 3>> kept;
    for (std::size_t t = 0; t < tris.size(); ++t) {
        if (!alive[t]) continue;
        std::array<int, 3> tri = tris[t];
        const Eigen::Vector3d n = (pt(tri[1]) - pt(tri[0])).cross(pt(tri[2]) - pt(tri[0]));
        if (n.dot(normal) < 0.0) std::swap(tri[1], tri[2]);
        kept.push_back(tri);
    }
    Triangles out(static_cast<Eigen::Index>(kept.size()), 3);
    for (std::size_t t = 0; t < kept.size(); ++t)
        for (int k = 0; k < 3; ++k)
            out(static_cast<Eigen::Index>(t), k) =
                    order[static_cast<std::size_t>(kept[t][static_cast<std::size_t>(k)])];
    MarkerMesh mesh(pose.names, p_take, out, pose.frame);
    mesh.left_out_ = pose.left_out;
    return mesh;
}

MarkerMesh MarkerMesh::load(const std::string& path, const Take& take, std::optional<std::size_t> reference_frame) {
    detail::LineReader reader(path);
    check_coordinates(take, "marker mesh");
    const ReferencePose pose = reference_pose(take, reference_frame);
    std::unordered_map<std::string, int> index;
    for (std::size_t i = 0; i < pose.names.size(); ++i) index[pose.names[i]] = static_cast<int>(i);
    std::unordered_map<std::string, const LeftOutMarker*> left_out;
    for (const LeftOutMarker& l : pose.left_out) left_out[l.name] = &l;
    std::vector<std::array<int, 3>> tris;
    std::map<std::array<int, 3>, std::size_t> first_line;
    std::string_view line;
    while (reader.next(line)) {
        const std::size_t hash = line.find('#');
        if (hash != std::string_view::npos) line = line.substr(0, hash);
        std::vector<std::string> fields;
        std::string cur;
        for (char ch : line) {
            if (ch == ' ' || ch == '\t' || ch == ',') {
                if (!cur.empty()) fields.push_back(cur), cur.clear();
            } else {
                cur += ch;
            }
        }
        if (!cur.empty()) fields.push_back(cur);
        if (fields.empty()) continue;
        if (fields.size() != 3)
            reader.fail("a triangle needs three marker names, found " + std::to_string(fields.size()));
        std::array<int, 3> t{};
        for (int k = 0; k < 3; ++k) {
            auto it = index.find(fields[k]);
            if (it == index.end()) {
                const auto out = left_out.find(fields[k]);
                if (out != left_out.end())
                    reader.fail("marker '" + fields[k] + "' has no place in the reference pose (" +
                                out->second->reason + ")");
                reader.fail("unknown marker '" + fields[k] + "' (not in the take)");
            }
            t[k] = it->second;
        }
        if (t[0] == t[1] || t[1] == t[2] || t[0] == t[2]) reader.fail("the triangle repeats a marker");
        std::array<int, 3> key = t;
        std::sort(key.begin(), key.end());
        const auto [it, fresh] = first_line.emplace(key, reader.line_number());
        if (!fresh) reader.fail("the triangle repeats the one on line " + std::to_string(it->second));
        tris.push_back(t);
    }
    if (tris.empty()) throw FormatError(path + ": no triangles");
    Triangles out(static_cast<Eigen::Index>(tris.size()), 3);
    for (std::size_t t = 0; t < tris.size(); ++t)
        out.row(static_cast<Eigen::Index>(t)) << tris[t][0], tris[t][1], tris[t][2];
    MarkerMesh mesh(pose.names, pose.positions, out, pose.frame);
    mesh.left_out_ = pose.left_out;
    return mesh;
}

void MarkerMesh::save(const std::string& path) const {
    // load() splits lines at spaces, tabs and commas and cuts comments at '#'.
    for (const auto& n : names_)
        if (n.find_first_of(" \t\r\n,#") != std::string::npos)
            throw std::invalid_argument("cannot save the marker mesh to '" + path + "': marker name '" + n +
                                        "' holds a space, tab, newline, comma or '#', which a topology file "
                                        "cannot carry; rename the marker");
    detail::AtomicFile file(path, "");
    std::ofstream& out = file.stream();
    out << "# facecap_pcl marker mesh: " << triangles_.rows() << " triangles over " << names_.size()
        << " markers, one triangle per line as marker names\n";
    for (Eigen::Index t = 0; t < triangles_.rows(); ++t)
        out << names_[triangles_(t, 0)] << ' ' << names_[triangles_(t, 1)] << ' ' << names_[triangles_(t, 2)] << '\n';
    file.commit();
}

}  // namespace facecap_pcl
