// SPDX-License-Identifier: MIT
// facecap_pcl: registration of a face mesh to the markers and its per-region
// deformation (Park 2010 §5, Park & Hodgins 2006 §3).
#include "facecap_pcl/face_model.h"

#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <iomanip>
#include <limits>
#include <optional>
#include <set>
#include <sstream>
#include <stdexcept>
#include <unordered_map>

#include "detail/enum_names.h"
#include "detail/face_registration.h"

namespace facecap_pcl {
namespace {

constexpr detail::EnumName<DeformStage> kDeformStageNames[] = {
        {DeformStage::kRigid, "rigid"}, {DeformStage::kQuadratic, "quadratic"}, {DeformStage::kRbf, "rbf"}};

}  // namespace

const std::vector<std::string>& deform_stage_names() { return detail::enum_names_of<kDeformStageNames>(); }

DeformStage parse_deform_stage(const std::string& name) {
    return detail::parse_enum(kDeformStageNames, name, "deformation stage");
}

std::string to_string(DeformStage stage) { return detail::enum_name(kDeformStageNames, stage); }

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

QuadraticDeformation as_deformation(const RigidTransform& rigid) {
    QuadraticDeformation d;
    d.rigid = rigid;
    return d;
}

// --- the model's markers and reference pose ---------------------------------------

// The region map's markers, in take order.
std::vector<std::string> model_markers(const Take& take, const RegionMap& regions) {
    std::vector<std::string> markers;
    for (const auto& name : take.names())
        if (regions.weights.count(name)) markers.push_back(name);
    for (const auto& [name, w] : regions.weights)
        if (!take.has_marker(name))
            throw std::invalid_argument("region map marker '" + name + "' is not in the reference take");
    if (markers.size() < 3) throw std::invalid_argument("the face model needs at least 3 markers");
    return markers;
}

// The take's column of each of `markers`.
std::vector<std::size_t> take_columns(const Take& take, const std::vector<std::string>& markers) {
    std::vector<std::size_t> take_index(markers.size());
    for (std::size_t k = 0; k < markers.size(); ++k) {
        if (!take.has_marker(markers[k]))
            throw std::invalid_argument("face model marker '" + markers[k] + "' is not in the take");
        take_index[k] = take.marker_index(markers[k]);
    }
    return take_index;
}

// The frame the options name, or else the first where every marker is present.
long choose_reference_frame(const Take& take, const std::vector<std::size_t>& take_index,
                            const FaceModelOptions& options) {
    if (options.reference_frame) {
        if (*options.reference_frame >= take.num_frames())
            throw std::invalid_argument("reference frame " + std::to_string(*options.reference_frame) +
                                        " is past the take's " + std::to_string(take.num_frames()) + " frames");
        return static_cast<long>(*options.reference_frame);
    }
    long frame = -1;
    for (std::size_t f = 0; f < take.num_frames() && frame < 0; ++f) {
        bool all = true;
        for (std::size_t k = 0; k < take_index.size() && all; ++k) all = take.at(f, take_index[k]).allFinite();
        if (all) frame = static_cast<long>(f);
    }
    if (frame < 0) throw std::invalid_argument("no frame of the reference take has every marker of the face model");
    return frame;
}

// #M by 3: the markers in the reference frame.
RowMatrixX3d reference_pose(const Take& take, const std::vector<std::size_t>& take_index,
                            const std::vector<std::string>& markers, long frame) {
    const std::size_t nm = markers.size();
    RowMatrixX3d reference(static_cast<Eigen::Index>(nm), 3);
    for (std::size_t k = 0; k < nm; ++k) {
        const Eigen::Vector3d p = take.at(static_cast<std::size_t>(frame), take_index[k]);
        if (!p.allFinite())
            throw std::invalid_argument("marker '" + markers[k] + "' is missing in reference frame " +
                                        std::to_string(frame));
        reference.row(static_cast<Eigen::Index>(k)) = p.transpose();
    }
    return reference;
}

// Region weights alpha, #M by #regions, normalized per marker.
Eigen::MatrixXd region_weights(const RegionMap& regions, const std::vector<std::string>& markers) {
    const std::size_t nm = markers.size(), nr = regions.regions.size();
    Eigen::MatrixXd alpha = Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(nm), static_cast<Eigen::Index>(nr));
    for (std::size_t k = 0; k < nm; ++k) {
        const auto& w = regions.weights.at(markers[k]);
        for (std::size_t r = 0; r < nr; ++r) {
            const auto it = w.find(regions.regions[r]);
            if (it != w.end()) alpha(static_cast<Eigen::Index>(k), static_cast<Eigen::Index>(r)) = it->second;
        }
        alpha.row(static_cast<Eigen::Index>(k)) /= alpha.row(static_cast<Eigen::Index>(k)).sum();
    }
    for (std::size_t r = 0; r < nr; ++r)
        if ((alpha.col(static_cast<Eigen::Index>(r)).array() > 0.0).count() < 3)
            throw std::invalid_argument("region '" + regions.regions[r] + "' needs at least 3 markers");
    return alpha;
}

// The marker indices of the head's rigid fit.
std::vector<int> head_fit_markers(const RegionMap& regions, const std::vector<std::string>& markers) {
    std::vector<int> head;
    for (std::size_t k = 0; k < markers.size(); ++k)
        if (regions.head_markers.empty() || std::find(regions.head_markers.begin(), regions.head_markers.end(),
                                                      markers[k]) != regions.head_markers.end())
            head.push_back(static_cast<int>(k));
    if (head.size() < 3) throw std::invalid_argument("the head fit needs at least 3 markers");
    return head;
}

// --- deformation: set-up ----------------------------------------------------------

// Which stages run besides "rigid", which always does.
struct Stages {
    bool quadratic = false, rbf = false;
};

Stages parse_stages(const std::vector<std::string>& names) {
    Stages stages;
    for (const auto& s : names) {
        const DeformStage stage = parse_deform_stage(s);
        stages.quadratic |= stage == DeformStage::kQuadratic;
        stages.rbf |= stage == DeformStage::kRbf;
    }
    return stages;
}

// Per model marker: whether the options leave it out of every fit.
std::vector<bool> excluded_markers(const std::vector<std::string>& markers, const std::vector<std::string>& exclude) {
    std::vector<bool> excluded(markers.size(), false);
    for (const auto& name : exclude) {
        const auto it = std::find(markers.begin(), markers.end(), name);
        if (it == markers.end())
            throw std::invalid_argument("excluded marker '" + name + "' is not a marker of the face model");
        excluded[static_cast<std::size_t>(it - markers.begin())] = true;
    }
    return excluded;
}

// The result with its buffers sized and zeroed, and the report's per-take fields.
DeformResult empty_result(const Take& take, std::size_t nv, const std::vector<std::string>& markers,
                          const Triangles& faces, const Stages& stages) {
    const std::size_t nf = take.num_frames(), nm = markers.size();
    DeformResult result;
    result.num_frames = nf;
    result.num_vertices = nv;
    result.vertices.assign(nf * nv * 3, 0.0f);
    result.marker_names = markers;
    result.marker_surface.assign(nf * nm * 3, 0.0f);
    result.faces = faces;
    result.rate = take.rate();
    result.first_frame = take.first_frame();
    result.units = take.units();
    DeformReport& report = result.report;
    report.stages = {to_string(DeformStage::kRigid)};
    if (stages.quadratic) report.stages.push_back(to_string(DeformStage::kQuadratic));
    if (stages.rbf) report.stages.push_back(to_string(DeformStage::kRbf));
    report.frames = nf;
    report.flipped_triangles.assign(nf, 0);
    return result;
}

// One region over the take: its members, their alpha, the vertices it moves,
// and what carries from one frame to the next.
struct DeformRegion {
    std::vector<int> members;
    std::vector<double> alpha;
    std::vector<int> verts;
    std::vector<double> beta;
    std::unordered_map<std::uint64_t, RbfInterpolant> rbf;  // by present-members mask
    double radius = 0.0;                                    // largest marker distance from the reference centroid
    QuadraticDeformation previous;                          // the last quadratic fit, the warm start
    bool has_previous = false;
};

// The largest distance of a member from the members' reference centroid.
double region_radius(const std::vector<int>& members, const RowMatrixX3d& reference) {
    Eigen::Vector3d centre = Eigen::Vector3d::Zero();
    for (int k : members) centre += reference.row(k).transpose() / static_cast<double>(members.size());
    double radius = 0.0;
    for (int k : members) radius = std::max(radius, (reference.row(k).transpose() - centre).norm());
    return radius;
}

// The regions named in `names`, each with its report (name, members)
// appended to `report`.
std::vector<DeformRegion> deform_regions(const std::vector<std::string>& names, const std::vector<std::string>& markers,
                                         const Eigen::MatrixXd& marker_weights, const Eigen::MatrixXd& vertex_weights,
                                         const RowMatrixX3d& reference, DeformReport& report) {
    const std::size_t nm = markers.size(), nr = names.size();
    const auto nv = static_cast<std::size_t>(vertex_weights.rows());
    std::vector<DeformRegion> reg(nr);
    for (std::size_t r = 0; r < nr; ++r) {
        RegionReport rr;
        rr.name = names[r];
        for (std::size_t k = 0; k < nm; ++k) {
            const double a = marker_weights(static_cast<Eigen::Index>(k), static_cast<Eigen::Index>(r));
            if (a > 0.0) {
                reg[r].members.push_back(static_cast<int>(k));
                reg[r].alpha.push_back(a);
                rr.markers.push_back(markers[k]);
            }
        }
        if (reg[r].members.size() > 64) throw std::invalid_argument("region '" + rr.name + "' has over 64 markers");
        reg[r].radius = region_radius(reg[r].members, reference);
        for (std::size_t v = 0; v < nv; ++v) {
            const double b = vertex_weights(static_cast<Eigen::Index>(v), static_cast<Eigen::Index>(r));
            if (b > 0.0) {
                reg[r].verts.push_back(static_cast<int>(v));
                reg[r].beta.push_back(b);
            }
        }
        rr.status.reserve(report.frames);
        report.regions.push_back(std::move(rr));
    }
    return reg;
}

// The vertices with a positive weight for the rigid head (the last column).
std::vector<int> head_vertices(const Eigen::MatrixXd& vertex_weights) {
    const Eigen::Index head = vertex_weights.cols() - 1;
    std::vector<int> verts;
    for (Eigen::Index v = 0; v < vertex_weights.rows(); ++v)
        if (vertex_weights(v, head) > 0.0) verts.push_back(static_cast<int>(v));
    return verts;
}

// Triangle t's normal, not normalized.
Eigen::Vector3d face_normal(const RowMatrixX3d& verts, const Triangles& faces, Eigen::Index t) {
    return (verts.row(faces(t, 1)) - verts.row(faces(t, 0)))
            .cross(verts.row(faces(t, 2)) - verts.row(faces(t, 0)))
            .transpose();
}

std::vector<Eigen::Vector3d> face_normals(const RowMatrixX3d& verts, const Triangles& faces) {
    std::vector<Eigen::Vector3d> normals(static_cast<std::size_t>(faces.rows()));
    for (Eigen::Index t = 0; t < faces.rows(); ++t) normals[static_cast<std::size_t>(t)] = face_normal(verts, faces, t);
    return normals;
}

// --- deformation: one frame ---------------------------------------------------------

// One frame of the take as the fits read it: the model's reference pose
// (#M by 3), the take's column of each model marker, and which are present.
struct FrameView {
    const RowMatrixX3d& reference;
    const Take& take;
    const std::vector<std::size_t>& take_index;
    std::size_t f;
    const std::vector<bool>& present;
};

// The markers `use`, in the reference pose and in the frame: #use by 3 each.
struct MarkerPairs {
    RowMatrixX3d src, dst;
};

MarkerPairs gather_pairs(const std::vector<int>& use, const FrameView& frame) {
    MarkerPairs p{RowMatrixX3d(static_cast<Eigen::Index>(use.size()), 3),
                  RowMatrixX3d(static_cast<Eigen::Index>(use.size()), 3)};
    for (std::size_t i = 0; i < use.size(); ++i) {
        p.src.row(static_cast<Eigen::Index>(i)) = frame.reference.row(use[i]);
        p.dst.row(static_cast<Eigen::Index>(i)) =
                frame.take.at(frame.f, frame.take_index[static_cast<std::size_t>(use[i])]).transpose();
    }
    return p;
}

// The head's rigid motion; kept from the last frame when too few head
// markers are present.
void fit_head(const std::vector<int>& head_markers, const FrameView& frame, RigidTransform& head) {
    std::vector<int> use;
    for (int k : head_markers)
        if (frame.present[static_cast<std::size_t>(k)]) use.push_back(k);
    if (use.size() >= 3) {
        const auto [src, dst] = gather_pairs(use, frame);
        head = horn_fit(src, dst);
    }
}

void add_head_motion(const std::vector<int>& head_verts, const Eigen::MatrixXd& vertex_weights,
                     const RowMatrixX3d& vertices, const RigidTransform& head, RowMatrixX3d& acc) {
    const Eigen::Index column = vertex_weights.cols() - 1;
    for (int v : head_verts)
        acc.row(v) += vertex_weights(v, column) * head.apply(vertices.row(v).transpose()).transpose();
}

// A region's members present in the frame, their alpha, and the member
// slots they fill as a bit mask.
struct PresentMembers {
    std::vector<int> use;
    std::vector<double> w;
    std::uint64_t mask = 0;
};

PresentMembers present_members(const DeformRegion& R, const std::vector<bool>& present) {
    PresentMembers p;
    for (std::size_t i = 0; i < R.members.size(); ++i)
        if (present[static_cast<std::size_t>(R.members[i])]) {
            p.use.push_back(R.members[i]);
            p.w.push_back(R.alpha[i]);
            p.mask |= std::uint64_t{1} << i;
        }
    return p;
}

// A region's map in one frame, and its RBF stage's coefficients when it ran.
struct RegionFit {
    QuadraticDeformation def;
    std::optional<Eigen::MatrixX3d> coef;
    const RbfInterpolant* interp = nullptr;
};

void record_solver(RegionReport& rr, const std::string& status, int iterations, double final_cost) {
    rr.status.push_back(status);
    rr.iterations.push_back(iterations);
    rr.final_cost.push_back(final_cost);
}

// Too few markers: the region follows the head.
QuadraticDeformation fallback_fit(DeformRegion& R, const RigidTransform& head, RegionReport& rr) {
    record_solver(rr, "FALLBACK", 0, 0.0);
    ++rr.fallback_frames;
    R.has_previous = false;
    return as_deformation(head);
}

// Horn's weighted rigid fit, about the markers' centroid.
QuadraticDeformation rigid_horn_fit(const RowMatrixX3d& src, const RowMatrixX3d& dst, const Eigen::VectorXd& wv,
                                    RegionReport& rr) {
    QuadraticDeformation def = as_deformation(horn_fit(src, dst, wv));
    def.centroid = src.colwise().mean().transpose();
    record_solver(rr, "RIGID", 0, 0.0);
    return def;
}

// The Ceres fit, its quadratic terms only with enough markers, started from
// the region's last fit when warm starts are on.
QuadraticDeformation quadratic_ceres_fit(DeformRegion& R, const RowMatrixX3d& src, const RowMatrixX3d& dst,
                                         const Eigen::VectorXd& wv, const DeformOptions& options, RegionReport& rr) {
    const int n = static_cast<int>(src.rows());
    QuadraticFitOptions qo = options.quadratic;
    qo.fit_quadratic = qo.fit_quadratic && n >= options.min_markers_quadratic;
    QuadraticDeformation* warm = options.warm_start && R.has_previous ? &R.previous : nullptr;
    if (warm && !qo.fit_quadratic) warm->quadratic.setZero();
    const QuadraticFitResult fit = fit_quadratic(src, dst, wv, warm, qo);
    record_solver(rr, fit.summary.status, fit.summary.iterations, fit.summary.final_cost);
    if (fit.summary.status != "CONVERGENCE") ++rr.not_converged;
    R.previous = fit.deformation;
    R.has_previous = true;
    return fit.deformation;
}

// The markers' residuals after `def`, in the region's rotated frame.
RowMatrixX3d region_residual(const QuadraticDeformation& def, const RowMatrixX3d& src, const RowMatrixX3d& dst) {
    RowMatrixX3d resid(src.rows(), 3);
    for (Eigen::Index i = 0; i < src.rows(); ++i)
        resid.row(i) = (def.rigid.rotation.transpose() * (dst.row(i).transpose() - def.apply(src.row(i).transpose())))
                               .transpose();
    return resid;
}

// The region's interpolant over the present members `mask`, built at its
// first use and kept.
const RbfInterpolant& region_rbf(DeformRegion& R, std::uint64_t mask, const RowMatrixX3d& src,
                                 const DeformOptions& options) {
    auto it = R.rbf.find(mask);
    if (it == R.rbf.end()) {
        const double smoothing = options.rbf_smoothing * R.radius;
        std::optional<RbfInterpolant> made;
        if (options.rbf_affine && src.rows() >= 4) {
            try {
                made.emplace(src, true, smoothing);
            } catch (const std::invalid_argument&) {}
        }
        if (!made) made.emplace(src, false, smoothing);
        it = R.rbf.emplace(mask, std::move(*made)).first;
    }
    return it->second;
}

// The region's fits in one frame, in stage order: rigid (Horn) or quadratic
// (Ceres), then the radial-basis residual. Records them in `rr`.
RegionFit solve_region(DeformRegion& R, const FrameView& frame, const RigidTransform& head,
                       const DeformOptions& options, const Stages& stages, RegionReport& rr) {
    const PresentMembers p = present_members(R, frame.present);
    RegionFit out;
    double rms = 0.0;
    if (p.use.size() < 3) {
        out.def = fallback_fit(R, head, rr);
    } else {
        const auto [src, dst] = gather_pairs(p.use, frame);
        const Eigen::VectorXd wv = Eigen::Map<const Eigen::VectorXd>(p.w.data(), static_cast<Eigen::Index>(p.w.size()));
        const int n = static_cast<int>(p.use.size());
        if (stages.quadratic && n >= options.min_markers_affine)
            out.def = quadratic_ceres_fit(R, src, dst, wv, options, rr);
        else
            out.def = rigid_horn_fit(src, dst, wv, rr);
        const RowMatrixX3d resid = region_residual(out.def, src, dst);
        rms = std::sqrt(resid.squaredNorm() / static_cast<double>(src.rows()));
        if (stages.rbf) {
            out.interp = &region_rbf(R, p.mask, src, options);
            out.coef = out.interp->solve(resid);
        }
    }
    rr.rms_residual.push_back(rms);
    return out;
}

// Adds the region's map at its vertices, weighted by beta, to `acc`. The
// non-rigid part is evaluated at the vertex clamped to the region's extent.
void blend_region(const DeformRegion& R, const RegionFit& fit, const RowMatrixX3d& vertices,
                  double extrapolation_radius, RowMatrixX3d& acc) {
    const QuadraticDeformation& def = fit.def;
    RowMatrixX3d pts(static_cast<Eigen::Index>(R.verts.size()), 3);
    for (std::size_t i = 0; i < R.verts.size(); ++i) pts.row(static_cast<Eigen::Index>(i)) = vertices.row(R.verts[i]);
    const double limit = extrapolation_radius > 0.0 ? extrapolation_radius * R.radius : kInf;
    RowMatrixX3d clamped(pts.rows(), 3);
    for (Eigen::Index i = 0; i < pts.rows(); ++i) {
        const Eigen::Vector3d u = pts.row(i).transpose() - def.centroid;
        const double n = u.norm();
        clamped.row(i) = (def.centroid + (n > limit ? u * (limit / n) : u)).transpose();
    }
    RowMatrixX3d extra;
    if (fit.coef) extra = fit.interp->evaluate(clamped, *fit.coef);
    for (std::size_t i = 0; i < R.verts.size(); ++i) {
        const auto ii = static_cast<Eigen::Index>(i);
        const Eigen::Vector3d q = pts.row(ii).transpose(), qc = clamped.row(ii).transpose();
        // R (q + D(q_c) + rbf(q_c)) + t, with D the linear + quadratic displacement.
        Eigen::Vector3d local = q + (def.rigid.rotation.transpose() * (def.apply(qc) - def.rigid.translation) - qc);
        if (fit.coef) local += extra.row(ii).transpose();
        acc.row(R.verts[i]) += R.beta[i] * def.rigid.apply(local).transpose();
    }
}

// Frame f of the result: the blended vertices and each marker's bound surface point on them.
void write_frame(const RowMatrixX3d& acc, const Triangles& faces, const std::vector<SurfacePoint>& bound, std::size_t f,
                 DeformResult& result) {
    const std::size_t nv = result.num_vertices, nm = bound.size();
    float* out = &result.vertices[f * nv * 3];
    for (std::size_t v = 0; v < nv; ++v)
        for (int c = 0; c < 3; ++c)
            out[v * 3 + static_cast<std::size_t>(c)] = static_cast<float>(acc(static_cast<Eigen::Index>(v), c));
    for (std::size_t k = 0; k < nm; ++k) {
        const Eigen::Vector3d s = detail::on_triangle(acc, faces, bound[k].triangle, bound[k].barycentric);
        for (int c = 0; c < 3; ++c)
            result.marker_surface[(f * nm + k) * 3 + static_cast<std::size_t>(c)] = static_cast<float>(s(c));
    }
}

// The triangles whose normal turns against the reference normal.
int count_flipped(const RowMatrixX3d& acc, const Triangles& faces, const std::vector<Eigen::Vector3d>& ref_normals) {
    int flipped = 0;
    for (Eigen::Index t = 0; t < faces.rows(); ++t)
        if (face_normal(acc, faces, t).dot(ref_normals[static_cast<std::size_t>(t)]) < 0.0) ++flipped;
    return flipped;
}

// Each region's per-take figures from its per-frame records.
void summarize_regions(std::vector<RegionReport>& regions, std::size_t nf) {
    for (auto& rr : regions) {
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

// --- FaceModel -----------------------------------------------------------------

FaceModel::FaceModel(const Eigen::Ref<const RowMatrixX3d>& vertices, const Triangles& faces, const Take& reference_take,
                     RegionMap regions, const std::map<std::string, int>& correspondences,
                     const FaceModelOptions& options)
    : faces_(faces), regions_(std::move(regions)) {
    check_coordinates(reference_take, "FaceModel");
    detail::check_face_mesh(vertices, faces_);
    if (options.fade_end > options.support || options.fade_start > options.fade_end || options.fade_start < 0.0)
        throw std::invalid_argument("FaceModelOptions: need 0 <= fade_start <= fade_end <= support");
    regions_.validate();

    markers_ = model_markers(reference_take, regions_);
    const std::vector<std::size_t> take_index = take_columns(reference_take, markers_);
    reference_frame_ = choose_reference_frame(reference_take, take_index, options);
    reference_ = reference_pose(reference_take, take_index, markers_, reference_frame_);
    marker_weights_ = region_weights(regions_, markers_);
    head_ = head_fit_markers(regions_, markers_);

    // Registration: the similarity from the correspondences, then the
    // markers snapped to the surface (and the surface warped to them).
    const detail::Correspondences pairs =
            detail::gather_correspondences(vertices, markers_, reference_, correspondences);
    alignment_ = similarity_fit(pairs.mesh, pairs.markers);
    const Eigen::Index nv = vertices.rows();
    vertices_.resize(nv, 3);
    for (Eigen::Index v = 0; v < nv; ++v) vertices_.row(v) = alignment_.apply(vertices.row(v).transpose()).transpose();
    bound_ =
            detail::snap_and_warp(vertices_, faces_, reference_, markers_, pairs.bound_vertex, options.warp_to_markers);

    // Geodesic weights: the vertices' blend of the regions and the head.
    const std::vector<std::vector<double>> geo = detail::marker_geodesics(vertices_, faces_, bound_);
    spacing_ = detail::marker_spacing(geo, bound_, faces_);
    vertex_weights_ = detail::geodesic_vertex_weights(geo, marker_weights_, spacing_, nv, options);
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
    const Stages stages = parse_stages(options.stages);
    check_coordinates(take, "deform");
    const std::size_t nm = markers_.size(), nr = regions_.regions.size(), nf = take.num_frames();
    const std::vector<std::size_t> take_index = take_columns(take, markers_);
    const std::vector<bool> excluded = excluded_markers(markers_, options.exclude_markers);

    DeformResult result = empty_result(take, static_cast<std::size_t>(vertices_.rows()), markers_, faces_, stages);
    DeformReport& report = result.report;
    std::vector<DeformRegion> reg =
            deform_regions(regions_.regions, markers_, marker_weights_, vertex_weights_, reference_, report);
    const std::vector<int> head_verts = head_vertices(vertex_weights_);
    std::vector<Eigen::Vector3d> ref_normals;
    if (options.count_flipped) ref_normals = face_normals(vertices_, faces_);

    RigidTransform head;
    ProgressTicker ticker(progress, "deform", nf);
    RowMatrixX3d acc(vertices_.rows(), 3);
    for (std::size_t f = 0; f < nf; ++f) {
        std::vector<bool> present(nm);
        for (std::size_t k = 0; k < nm; ++k) present[k] = !excluded[k] && take.at(f, take_index[k]).allFinite();
        const FrameView frame{reference_, take, take_index, f, present};
        fit_head(head_, frame, head);
        acc.setZero();
        add_head_motion(head_verts, vertex_weights_, vertices_, head, acc);
        for (std::size_t r = 0; r < nr; ++r) {
            const RegionFit fit = solve_region(reg[r], frame, head, options, stages, report.regions[r]);
            blend_region(reg[r], fit, vertices_, options.extrapolation_radius, acc);
        }
        write_frame(acc, faces_, bound_, f, result);
        if (options.count_flipped) {
            const int flipped = count_flipped(acc, faces_, ref_normals);
            report.flipped_triangles[f] = flipped;
            if (flipped) ++report.frames_with_flips;
        }
        ticker.tick(f);
    }
    summarize_regions(report.regions, nf);
    report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return result;
}

}  // namespace facecap_pcl
