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
#include <set>
#include <sstream>
#include <stdexcept>
#include <unordered_map>

#include "detail/face_registration.h"

namespace facecap_pcl {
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
        if (regions.head_markers.empty() ||
            std::find(regions.head_markers.begin(), regions.head_markers.end(), markers[k]) !=
                    regions.head_markers.end())
            head.push_back(static_cast<int>(k));
    if (head.size() < 3) throw std::invalid_argument("the head fit needs at least 3 markers");
    return head;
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
    bound_ = detail::snap_and_warp(vertices_, faces_, reference_, markers_, pairs.bound_vertex,
                                   options.warp_to_markers);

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
            const Eigen::Vector3d s = detail::on_triangle(acc, faces_, bound_[k].triangle, bound_[k].barycentric);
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
