// SPDX-License-Identifier: MIT
// facecap_pcl: gap-fill models beside the local estimate.
#include "detail/fill_models.h"

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <numeric>
#include <unordered_map>

#include "detail/frame_gather.h"
#include "detail/rotations.h"

namespace facecap_pcl {
namespace detail {
namespace {

inline Eigen::Map<const Eigen::Vector3d> at3(const double* p, int i) {
    return Eigen::Map<const Eigen::Vector3d>(p + 3 * i);
}

// Smallest count of leading singular values whose squares reach `share`.
Eigen::Index components_for(const Eigen::VectorXd& s, double share) {
    const double total = s.squaredNorm();
    double acc = 0.0;
    for (Eigen::Index k = 0; k < s.size(); ++k) {
        acc += s(k) * s(k);
        if (acc >= share * total) return k + 1;
    }
    return s.size();
}

// Evenly spaced picks of at most `cap` items.
std::vector<std::size_t> thin(const std::vector<std::size_t>& v, std::size_t cap) {
    if (v.size() <= cap) return v;
    std::vector<std::size_t> out;
    for (std::size_t k = 0; k < cap; ++k) out.push_back(v[k * v.size() / cap]);
    return out;
}

bool present_over(const Take& t, std::size_t m, std::size_t a, std::size_t b) {
    for (std::size_t f = a; f <= b; ++f)
        if (!t.present(f, m)) return false;
    return true;
}

std::uint64_t next_model_id() {
    static std::atomic<std::uint64_t> next{1};
    return next++;
}

// The calling thread's cache of one model's factorizations (`owner`, its
// id), by key: emptied when another model asks for it, or when it holds
// more than `capacity` entries.
template <typename Factor>
std::unordered_map<std::uint64_t, Factor>& factor_cache(std::uint64_t owner, std::size_t capacity) {
    struct Cache {
        std::unordered_map<std::uint64_t, Factor> map;
        std::uint64_t owner = 0;
    };
    thread_local Cache tls;
    Cache& c = tls;  // (one lookup of the thread's storage; in a shared library each is a call)
    if (c.owner != owner || c.map.size() > capacity) {
        c.map.clear();
        c.owner = owner;
    }
    return c.map;
}

}  // namespace

LocalPca::LocalPca(const Take& take, const std::vector<int>& cols, const LocalPredictor& pred, int threads,
                   double variance, std::size_t max_frames)
    : pred_(&pred), models_(cols.size()), id_(next_model_id()) {
    const MarkerMesh& mesh = pred.mesh();
    const std::size_t nf = take.num_frames(), words = (cols.size() + 63) / 64;
    // Which markers each frame holds, as bits (mesh order), so that each
    // neighborhood finds its complete frames with a few word operations.
    std::vector<std::uint64_t> held(nf * words, 0);
#pragma omp parallel for schedule(static) num_threads(std::max(threads, 1))
    for (std::size_t f = 0; f < nf; ++f)
        for (std::size_t i = 0; i < cols.size(); ++i)
            if (take.present(f, cols[i])) held[f * words + i / 64] |= std::uint64_t{1} << (i % 64);
    // One model per marker, each from its own frames: in parallel.
#pragma omp parallel for schedule(dynamic) num_threads(std::max(threads, 1))
    for (std::size_t j = 0; j < cols.size(); ++j) {
        std::vector<double> pos;
        const std::vector<int>& nb = mesh.neighbors(j);
        const std::size_t dims = 3 * nb.size();
        std::vector<std::uint64_t> need(words, 0);
        need[j / 64] |= std::uint64_t{1} << (j % 64);
        for (const int k : nb) need[static_cast<std::size_t>(k) / 64] |= std::uint64_t{1} << (k % 64);
        std::vector<std::size_t> frames;
        for (std::size_t f = 0; f < nf; ++f) {
            bool all = true;
            for (std::size_t q = 0; q < words && all; ++q) all = (held[f * words + q] & need[q]) == need[q];
            if (all) frames.push_back(f);
        }
        frames = thin(frames, max_frames);
        if (nb.size() < 2 || frames.size() < std::max<std::size_t>(dims, 30)) continue;
        Eigen::MatrixXd z(frames.size(), dims);
        std::size_t rows = 0;
        for (std::size_t f : frames) {
            detail::gather_frame(take, cols, f, pos);
            Eigen::Matrix3d r;
            if (!pred.relative_rotation(static_cast<int>(j), pos.data(), &r)) continue;
            for (std::size_t k = 0; k < nb.size(); ++k)
                z.block<1, 3>(rows, 3 * k) =
                        (r.transpose() * (at3(pos.data(), nb[k]) - at3(pos.data(), static_cast<int>(j)))).transpose();
            ++rows;
        }
        if (rows < std::max<std::size_t>(dims, 30)) continue;
        z.conservativeResize(rows, Eigen::NoChange);
        Model& md = models_[j];
        md.mean = z.colwise().mean().transpose();
        const Eigen::MatrixXd c = z.rowwise() - md.mean.transpose();
        // The principal axes from the eigen-decomposition of c^T c (dims x
        // dims): its eigenvalues are c's squared singular values. Only the
        // leading axes are kept, where squaring costs no accuracy; a
        // bidiagonal SVD of c gave the same model and cost a minute to compile.
        const Eigen::MatrixXd gram = c.transpose() * c;
        const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(gram);
        if (eig.info() != Eigen::Success) continue;
        const Eigen::VectorXd s = eig.eigenvalues().reverse().cwiseMax(0.0).cwiseSqrt();
        const Eigen::Index k = components_for(s, variance);
        md.basis = eig.eigenvectors().rightCols(k).rowwise().reverse();
        md.lambda = 1e-3 * s(0) * s(0) / static_cast<double>(rows - 1);
        md.ok = true;
    }
}

bool LocalPca::predict_from(int j, int i, const double* positions, Eigen::Vector3d* out, int exclude,
                            const Eigen::Matrix3d* rotation) const {
    const Model& md = models_[j];
    if (!md.ok) return false;
    Eigen::Matrix3d r;
    if (rotation)
        r = *rotation;
    else if (!pred_->relative_rotation(j, positions, &r, i, exclude))
        return false;
    const std::vector<int>& nb = pred_->mesh().neighbors(j);
    // The thread's buffers, looked up once (in a shared library each lookup is a call).
    struct Buffers {
        std::vector<Eigen::Index> obs;
        Eigen::VectorXd y;
    };
    thread_local Buffers tls;
    Buffers& buf = tls;
    std::vector<Eigen::Index>& obs = buf.obs;
    obs.clear();
    Eigen::Index target = -1;
    std::uint64_t mask = 0;
    for (std::size_t k = 0; k < nb.size(); ++k) {
        if (nb[k] == i)
            target = static_cast<Eigen::Index>(k);
        else if (nb[k] != exclude && detail::finite3(positions + 3 * nb[k])) {
            obs.push_back(static_cast<Eigen::Index>(k));
            if (k < 32) mask |= std::uint64_t{1} << k;
        }
    }
    if (target < 0 || obs.empty()) return false;
    const Eigen::Index n_obs = 3 * static_cast<Eigen::Index>(obs.size());
    const Eigen::Index kk = std::min<Eigen::Index>(md.basis.cols(), n_obs - 1);
    if (kk < 1) return false;
    // The ridge fit is linear in the observed local coordinates y:
    // z_i = mean_i + M y, M = B_i (U^T U + lambda I)^-1 U^T (3 by n_obs; U
    // the basis rows of the observed neighbors, B_i the target's). M depends
    // only on the target and on which neighbors are observed: a gap fills
    // frame after frame with the same ones, so it is kept per thread (keyed
    // by model, marker, target and observed set), computed once.
    struct Factor {
        Eigen::Matrix<double, 3, Eigen::Dynamic, Eigen::RowMajor> m;
    };
    auto& cache = factor_cache<Factor>(id_, 1024);
    const bool cacheable = nb.size() <= 32 && j < (1 << 24);
    const std::uint64_t key = (static_cast<std::uint64_t>(target) << 56) | (static_cast<std::uint64_t>(j) << 32) | mask;
    Factor local;
    Factor* fac = nullptr;
    if (cacheable) {
        const auto it = cache.find(key);
        if (it != cache.end()) fac = &it->second;
    }
    if (!fac) {
        fac = cacheable ? &cache[key] : &local;
        Eigen::MatrixXd u(n_obs, kk);
        for (std::size_t t = 0; t < obs.size(); ++t)
            u.middleRows(3 * static_cast<Eigen::Index>(t), 3) = md.basis.block(3 * obs[t], 0, 3, kk);
        const Eigen::LDLT<Eigen::MatrixXd> ldlt(u.transpose() * u + md.lambda * Eigen::MatrixXd::Identity(kk, kk));
        fac->m.noalias() = md.basis.block(3 * target, 0, 3, kk) * ldlt.solve(u.transpose());
    }
    Eigen::VectorXd& y = buf.y;
    y.resize(n_obs);
    for (std::size_t t = 0; t < obs.size(); ++t) {
        const Eigen::Vector3d zk = r.transpose() * (at3(positions, nb[obs[t]]) - at3(positions, j));
        y.segment<3>(3 * static_cast<Eigen::Index>(t)) = zk - md.mean.segment<3>(3 * obs[t]);
    }
    Eigen::Vector3d zi = md.mean.segment<3>(3 * target);
    for (int c = 0; c < 3; ++c) zi(c) += fac->m.row(c).dot(y);
    *out = at3(positions, j) + r * zi;
    return true;
}

int LocalPca::predict(int i, const double* positions, Eigen::Vector3d* out,
                      const LocalPredictor::NeighborFits* fits) const {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero(), one;
    int n = 0;
    const std::vector<int>& nbs = pred_->mesh().neighbors(i);
    for (std::size_t q = 0; q < nbs.size(); ++q) {
        const int j = nbs[q];
        if (!detail::finite3(positions + 3 * j)) continue;
        // Without a fit j has no rotation, and predict_from would find none either.
        if (fits && !fits->ok[q]) continue;
        if (predict_from(j, i, positions, &one, -1, fits ? &fits->rotation[q] : nullptr)) sum += one, ++n;
    }
    if (n > 0) *out = sum / n;
    return n;
}

namespace {

// The variance of get(0), ..., get(n - 1) (two passes: the lab's offsets do not
// enter the sums).
template <class Get>
double variance_of(std::size_t n, const Get& get) {
    double mean = 0.0;
    for (std::size_t q = 0; q < n; ++q) mean += get(q);
    mean /= static_cast<double>(n);
    double ss = 0.0;
    for (std::size_t q = 0; q < n; ++q) ss += (get(q) - mean) * (get(q) - mean);
    return ss / static_cast<double>(n);
}

// The `keep` markers of lowest score (ties: the first name).
std::vector<int> lowest(std::vector<std::pair<double, int>> scored, const MarkerMesh& mesh, std::size_t keep) {
    std::sort(scored.begin(), scored.end(), [&](const auto& a, const auto& b) {
        if (a.first != b.first) return a.first < b.first;
        return mesh.names()[static_cast<std::size_t>(a.second)] < mesh.names()[static_cast<std::size_t>(b.second)];
    });
    std::vector<int> out;
    for (std::size_t q = 0; q < scored.size() && q < keep; ++q) out.push_back(scored[q].second);
    return out;
}

}  // namespace

DonorRanking rank_donors(const Take& take, const std::vector<int>& cols, const MarkerMesh& mesh,
                         const std::vector<std::uint8_t>& here, std::size_t keep, int threads, std::size_t max_frames) {
    constexpr std::size_t kMinTogether = 10;
    const std::size_t nm = take.num_markers(), mm = cols.size();
    // The take's frames, evenly thinned as the PCAs thin theirs.
    std::vector<std::size_t> frames(take.num_frames());
    std::iota(frames.begin(), frames.end(), std::size_t{0});
    frames = thin(frames, std::max<std::size_t>(max_frames, 1));
    DonorRanking out;
    out.by_offset.resize(mm);
    out.by_distance.resize(mm);
#pragma omp parallel num_threads(threads)
    {
        std::vector<Eigen::Vector3d> offset;
        std::vector<double> distance;
#pragma omp for schedule(dynamic)
        for (std::size_t i = 0; i < mm; ++i) {
            std::vector<std::pair<double, int>> by_offset, by_distance;
            for (std::size_t k = 0; k < mm; ++k) {
                if (k == i) continue;
                offset.clear();
                distance.clear();
                for (std::size_t f : frames)
                    if (here[f * nm + cols[i]] && here[f * nm + cols[k]]) {
                        offset.push_back(take.at(f, cols[i]) - take.at(f, cols[k]));
                        distance.push_back(offset.back().norm());
                    }
                const std::size_t n = offset.size();
                if (n < kMinTogether) continue;
                double spread = 0.0;
                for (int c = 0; c < 3; ++c) spread += variance_of(n, [&](std::size_t q) { return offset[q](c); });
                by_offset.emplace_back(spread, static_cast<int>(k));
                by_distance.emplace_back(variance_of(n, [&](std::size_t q) { return distance[q]; }),
                                         static_cast<int>(k));
            }
            out.by_offset[i] = lowest(std::move(by_offset), mesh, keep);
            out.by_distance[i] = lowest(std::move(by_distance), mesh, keep);
        }
    }
    return out;
}

void fill_pattern(const Take& in, Take& out, const std::vector<int>& cols, const std::vector<Gap>& gaps,
                  const std::vector<bool>& blocked) {
    const std::size_t nf = in.num_frames();
    const std::size_t window = static_cast<std::size_t>(std::lround(in.rate()));  // 1 s each side
    std::vector<int> mesh_of(in.num_markers(), -1);
    for (std::size_t i = 0; i < cols.size(); ++i) mesh_of[cols[i]] = static_cast<int>(i);
    for (std::size_t g = 0; g < gaps.size(); ++g) {
        const Gap& gap = gaps[g];
        if (!gap.interior || blocked[g] || mesh_of[gap.marker] < 0) continue;
        const std::size_t m = gap.marker, a = gap.first - 1, b = gap.first + gap.length;
        // The donor: present over [a, b], best correlated with the target
        // (mean Pearson r over the axes) on the samples around the gap.
        int donor = -1;
        double best = -2.0;
        for (std::size_t k = 0; k < cols.size(); ++k) {
            const std::size_t d = cols[k];
            if (d == m || !present_over(in, d, a, b)) continue;
            std::vector<std::size_t> win;
            for (std::size_t f = a > window ? a - window : 0; f <= std::min(nf - 1, b + window); ++f)
                if ((f <= a || f >= b) && in.present(f, m) && in.present(f, d)) win.push_back(f);
            if (win.size() < 5) continue;
            double r = 0.0;
            for (int c = 0; c < 3; ++c) {
                double sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0;
                for (std::size_t f : win) {
                    const double x = in.at(f, m)(c), y = in.at(f, d)(c);
                    sx += x, sy += y, sxx += x * x, syy += y * y, sxy += x * y;
                }
                const double n = static_cast<double>(win.size());
                const double cov = sxy - sx * sy / n, vx = sxx - sx * sx / n, vy = syy - sy * sy / n;
                r += (vx > 0 && vy > 0) ? cov / std::sqrt(vx * vy) : 0.0;
            }
            if (r / 3.0 > best) best = r / 3.0, donor = static_cast<int>(d);
        }
        if (donor < 0) continue;
        const Eigen::Vector3d fa = in.at(a, m), fb = in.at(b, m), da = in.at(a, donor), db = in.at(b, donor);
        for (std::size_t f = gap.first; f < b; ++f) {
            const double t = static_cast<double>(f - a) / static_cast<double>(b - a);
            out.at(f, m) = ((1 - t) * fa + t * fb) - ((1 - t) * da + t * db) + in.at(f, donor);
            out.flags()[f * out.num_markers() + m] = kFilled;
        }
    }
}

void fill_rigid(const Take& in, Take& out, const MarkerMesh& mesh, const std::vector<int>& cols,
                const std::vector<Gap>& gaps, const std::vector<bool>& blocked) {
    const std::size_t nf = in.num_frames();
    std::vector<int> mesh_of(in.num_markers(), -1);
    for (std::size_t i = 0; i < cols.size(); ++i) mesh_of[cols[i]] = static_cast<int>(i);
    for (std::size_t g = 0; g < gaps.size(); ++g) {
        const Gap& gap = gaps[g];
        const int i = mesh_of[gap.marker];
        if (blocked[g] || i < 0) continue;
        const bool has_a = gap.first > 0, has_b = gap.first + gap.length < nf;
        const std::size_t a = has_a ? gap.first - 1 : gap.first;
        const std::size_t b = has_b ? gap.first + gap.length : gap.first + gap.length - 1;
        // Donors: 1-ring, then 2-ring neighbors present over the whole span.
        std::vector<int> donors;
        std::vector<int> ring = mesh.neighbors(i);
        for (int pass = 0; pass < 2 && donors.size() < 3; ++pass) {
            for (int k : ring)
                if (k != i && std::find(donors.begin(), donors.end(), k) == donors.end() &&
                    present_over(in, cols[k], a, b))
                    donors.push_back(k);
            std::vector<int> next;
            for (int k : ring)
                for (int q : mesh.neighbors(k))
                    if (q != i && std::find(ring.begin(), ring.end(), q) == ring.end()) next.push_back(q);
            ring = next;
        }
        if (donors.size() < 3) continue;
        auto cloud = [&](std::size_t f) {
            Eigen::Matrix3Xd c(3, donors.size());
            for (std::size_t k = 0; k < donors.size(); ++k) c.col(k) = in.at(f, cols[donors[k]]);
            return c;
        };
        const Eigen::Matrix3Xd ca = cloud(a), cb = cloud(b);
        for (std::size_t f = gap.first; f < gap.first + gap.length; ++f) {
            const Eigen::Matrix3Xd cf = cloud(f);
            Eigen::Vector3d pa = Eigen::Vector3d::Zero(), pb = Eigen::Vector3d::Zero();
            if (has_a) {
                const Eigen::Matrix4d t = Eigen::umeyama(ca, cf, false);
                pa = t.topLeftCorner<3, 3>() * in.at(a, gap.marker) + t.topRightCorner<3, 1>();
            }
            if (has_b) {
                const Eigen::Matrix4d t = Eigen::umeyama(cb, cf, false);
                pb = t.topLeftCorner<3, 3>() * in.at(b, gap.marker) + t.topRightCorner<3, 1>();
            }
            const double w =
                    has_a && has_b ? static_cast<double>(f - a) / static_cast<double>(b - a) : (has_a ? 0.0 : 1.0);
            out.at(f, gap.marker) = (1.0 - w) * pa + w * pb;
            out.flags()[f * out.num_markers() + gap.marker] = kFilled;
        }
    }
}

namespace {

// The rigid transform taking the present markers of `p` other than `skip`
// onto `pose`.
bool fit_to_pose(const double* p, const Eigen::Matrix3Xd& pose, Eigen::Matrix3d* r, Eigen::Vector3d* t,
                 Eigen::Index skip = -1) {
    thread_local std::vector<Eigen::Index> ids_tls;
    std::vector<Eigen::Index>& ids = ids_tls;  // (one lookup of the thread's storage)
    ids.clear();
    for (Eigen::Index k = 0; k < pose.cols(); ++k)
        if (k != skip && detail::finite3(p + 3 * k)) ids.push_back(k);
    return fit_rigid_pairs(
            ids.size(), [&](std::size_t k) { return Eigen::Vector3d(at3(p, static_cast<int>(ids[k]))); },
            [&](std::size_t k) { return Eigen::Vector3d(pose.col(ids[k])); }, r, t);
}

// out[c][j] = sum over r < nrows, in r order, of coef[r + c nrows] rows[r][j]
// (c < 3, j < n; coef column-major, nrows by 3): the first term a product,
// each next one added to it. Plain loops in AVX2 registers where the
// processor has them (chosen at run time; no fused multiply-add, so the
// sums are the same bit for bit).
__attribute__((target_clones("avx2", "default"))) void combine_rows(std::size_t n, std::size_t nrows,
                                                                    const double* coef, const double* const* rows,
                                                                    double* out0, double* out1, double* out2) {
    double* const out[3] = {out0, out1, out2};
    for (std::size_t c = 0; c < 3; ++c) {
        const double k = coef[c * nrows];
        const double* const row = rows[0];
        double* const o = out[c];
        for (std::size_t j = 0; j < n; ++j) o[j] = k * row[j];
    }
    for (std::size_t r = 1; r < nrows; ++r) {
        const double* const row = rows[r];
        for (std::size_t c = 0; c < 3; ++c) {
            const double k = coef[r + c * nrows];
            double* const o = out[c];
            for (std::size_t j = 0; j < n; ++j) o[j] += k * row[j];
        }
    }
}

}  // namespace

namespace {

// The rigid transform x -> r x + t into the principal axes of `pose` (its
// centroid at 0, its largest spread along x, the least along z; a proper
// rotation). Coordinates there do not depend on how the lab's axes lie: a
// rigid motion of the whole take moves the pose and its axes with it (up
// to the axes' signs, which a scale per axis and the PCA do not see).
void principal_frame(const Eigen::Matrix3Xd& pose, Eigen::Matrix3d* r, Eigen::Vector3d* t) {
    const Eigen::Vector3d c = pose.rowwise().mean();
    const Eigen::Matrix3Xd centred = pose.colwise() - c;
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(centred * centred.transpose());
    *r = eig.eigenvectors().rowwise().reverse().transpose();  // rows: the axes, largest spread first
    if (r->determinant() < 0.0) r->row(2) *= -1.0;
    *t = -(*r * c);
}

}  // namespace

GlobalPca::GlobalPca(const Take& take, const std::vector<int>& cols, const MarkerMesh& mesh, GlobalPcaFrame frame,
                     int threads, double variance, std::size_t max_frames)
    : stabilize_(frame == GlobalPcaFrame::kHead), id_(next_model_id()) {
    const bool stabilize = stabilize_;
    const std::size_t nf = take.num_frames(), mm = cols.size();
    std::vector<std::size_t> complete;
    for (std::size_t f = 0; f < nf; ++f) {
        bool all = true;
        for (std::size_t i = 0; i < mm && all; ++i) all = take.present(f, cols[i]);
        if (all) complete.push_back(f);
    }
    complete = thin(complete, max_frames);
    if (complete.size() < 10) return;
    const Eigen::Index dims = static_cast<Eigen::Index>(3 * mm);
    std::vector<std::vector<double>> frames(complete.size());
    for (std::size_t r = 0; r < complete.size(); ++r) detail::gather_frame(take, cols, complete[r], frames[r]);
    // The stabilized model brings frames onto the reference pose, the plain
    // one takes them as they are, both in the pose's principal axes (or the lab's).
    if (frame != GlobalPcaFrame::kLab) principal_frame(mesh.reference().transpose(), &frame_rot_, &frame_tr_);
    mean_pose_ = (frame_rot_ * mesh.reference().transpose()).colwise() + frame_tr_;
    Eigen::MatrixXd x(complete.size(), dims);
    // Two passes: bring every frame onto the pose, then onto the mean of those.
    for (int pass = 0; pass < (stabilize ? 2 : 1); ++pass) {
        for (std::size_t r = 0; r < complete.size(); ++r) {
            Eigen::Matrix3d rot = frame_rot_;
            Eigen::Vector3d tr = frame_tr_;
            if (stabilize) fit_to_pose(frames[r].data(), mean_pose_, &rot, &tr);
            for (std::size_t i = 0; i < mm; ++i)
                x.block<1, 3>(r, 3 * i) = (rot * at3(frames[r].data(), static_cast<int>(i)) + tr).transpose();
        }
        const Eigen::RowVectorXd m = x.colwise().mean();
        for (std::size_t i = 0; i < mm; ++i) mean_pose_.col(i) = m.segment<3>(3 * i).transpose();
    }
    mean_ = x.colwise().mean();
    sd_ = ((x.rowwise() - mean_).array().square().colwise().sum() / static_cast<double>(complete.size() - 1)).sqrt();
    for (Eigen::Index c = 0; c < dims; ++c)
        if (!(sd_(c) > 1e-12)) sd_(c) = 1.0;
    const Eigen::MatrixXd norm = (x.rowwise() - mean_).array().rowwise() / sd_.array();
    const double s = 2.0 * mesh.mean_edge_length();
    basis_.resize(mm);
    proj_.resize(mm);
    weight_.resize(mm);
    col_scale_.resize(mm);
    // Marker i's PCA is that of the data with column weights w: the right
    // singular vectors of X W are the eigenvectors of W (X^T X) W, so one
    // Gram matrix serves every marker (3M by 3M, not frames by 3M, per marker).
    Eigen::MatrixXd gram = Eigen::MatrixXd::Zero(dims, dims);
    gram.selfadjointView<Eigen::Lower>().rankUpdate(norm.transpose());
    gram = gram.selfadjointView<Eigen::Lower>();
    // One eigen-decomposition per marker: in parallel.
#pragma omp parallel for schedule(dynamic) num_threads(std::max(threads, 1))
    for (std::size_t i = 0; i < mm; ++i) {
        Eigen::RowVectorXd w(dims);
        for (std::size_t k = 0; k < mm; ++k) {
            const double d = (mean_.segment<3>(3 * k) - mean_.segment<3>(3 * i)).norm();
            w.segment<3>(3 * k).setConstant(std::exp(-d * d / (2.0 * s * s)));
        }
        const Eigen::MatrixXd gw = w.transpose().asDiagonal() * gram * w.asDiagonal();
        const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(gw);
        // Descending, as singular values: sqrt of the (clamped) eigenvalues.
        const Eigen::VectorXd sv = eig.eigenvalues().reverse().cwiseMax(0.0).cwiseSqrt();
        const Eigen::Index k = components_for(sv, variance);
        // Stored transposed: row r of the basis is a contiguous column here.
        basis_[i] = eig.eigenvectors().rightCols(k).rowwise().reverse().transpose();
        proj_[i].noalias() = basis_[i].transpose() * basis_[i];
        weight_[i] = w;
        col_scale_[i] = w.array() / sd_.array();
    }
    ok_ = true;
}

namespace {

// GlobalPca::predict's per-thread buffers. x: the observed markers in the
// mean pose's frame (0 where unobserved); miss: the unobserved coordinates,
// the target's among them; obs: the observed coordinates, listed where a
// path needs them.
struct PcaBuffers {
    Eigen::VectorXd x, y, z, sol;
    Eigen::MatrixXd g, u;
    std::vector<Eigen::Index> miss, obs;
    Eigen::LLT<Eigen::MatrixXd, Eigen::Lower> llt;
    std::vector<const double*> p_rows;
};

// Where the solution is linear in x, xi = A x + b, kept per thread (see
// estimate_affine).
struct PcaAffine {
    std::uint64_t model = 0;  // with target and miss: what the entry is of, checked on a hit
    int target = -1;
    std::vector<Eigen::Index> miss;
    bool ok = false;                                              // false: the QR path
    Eigen::Matrix<double, 3, Eigen::Dynamic, Eigen::RowMajor> a;  // rows contiguous: three dot products
    Eigen::Vector3d b;
};

// One estimate of marker i from a frame: marker i's basis and column
// weights, the model's means and scales, the thread's buffers, and what the
// steps of the solve pass on.
struct PcaEstimate {
    PcaEstimate(const Eigen::MatrixXd& basis, const Eigen::RowVectorXd& weight, const Eigen::RowVectorXd& mean_in,
                const Eigen::RowVectorXd& sd_in, int target, Eigen::Index markers, PcaBuffers& buffers)
        : vt(basis), w(weight), mean(mean_in), sd(sd_in), i(target), mm(markers), buf(buffers) {}

    const Eigen::MatrixXd& vt;  // K by 3M
    const Eigen::RowVectorXd& w;
    const Eigen::RowVectorXd& mean;
    const Eigen::RowVectorXd& sd;
    const int i;
    const Eigen::Index mm;
    PcaBuffers& buf;
    Eigen::Index at_target = 0;  // the target's first coordinate in miss
    Eigen::Index kk = 0;         // the components solved for
    Eigen::Index nmiss = 0;
    Eigen::Vector3d yi;  // the target's standardized, weighted coordinates

    void observe(const double* p, const Eigen::Matrix3d& rot, const Eigen::Vector3d& tr);
    void list_observed();
    void standardize();
    void by_qr();
    Eigen::Vector3d unscaled(const Eigen::Vector3d& v) const;
    bool factorized();
};

// x and miss from the frame `p`, brought into the mean pose's frame.
void PcaEstimate::observe(const double* p, const Eigen::Matrix3d& rot, const Eigen::Vector3d& tr) {
    Eigen::VectorXd& x = buf.x;
    std::vector<Eigen::Index>& miss = buf.miss;
    x.resize(3 * mm);
    miss.clear();
    at_target = 0;
    for (Eigen::Index k = 0; k < mm; ++k) {
        if (k != i && detail::finite3(p + 3 * k)) {
            x.segment<3>(3 * k) = rot * at3(p, static_cast<int>(k)) + tr;
            continue;
        }
        if (k == i) at_target = static_cast<Eigen::Index>(miss.size());
        x.segment<3>(3 * k).setZero();
        for (int c = 0; c < 3; ++c) miss.push_back(3 * k + c);
    }
}

void PcaEstimate::list_observed() {
    std::vector<Eigen::Index>&miss = buf.miss, &obs = buf.obs;
    obs.clear();
    for (Eigen::Index k = 0, q = 0; k < 3 * mm; ++k) {
        if (q < static_cast<Eigen::Index>(miss.size()) && miss[static_cast<std::size_t>(q)] == k)
            ++q;
        else
            obs.push_back(k);
    }
}

// The standardized, weighted coordinates y (0 where unobserved).
void PcaEstimate::standardize() {
    list_observed();
    Eigen::VectorXd &x = buf.x, &y = buf.y;
    y.setZero(3 * mm);
    for (const Eigen::Index r : buf.obs) y(r) = (x(r) - mean(r)) / sd(r) * w(r);
}

// yi from the pivoted QR of the observed rows of the basis.
void PcaEstimate::by_qr() {
    const std::vector<Eigen::Index>& obs = buf.obs;
    const Eigen::VectorXd& y = buf.y;
    Eigen::MatrixXd vo(obs.size(), kk);
    Eigen::VectorXd yo(obs.size());
    for (std::size_t r = 0; r < obs.size(); ++r) {
        vo.row(static_cast<Eigen::Index>(r)) = vt.col(obs[r]).head(kk).transpose();
        yo(static_cast<Eigen::Index>(r)) = y(obs[r]);
    }
    const Eigen::VectorXd coef = vo.colPivHouseholderQr().solve(yo);
    for (int c = 0; c < 3; ++c) yi(c) = vt.col(3 * i + c).head(kk).dot(coef);
}

// Back from standardized, weighted coordinates to the mean pose's frame.
Eigen::Vector3d PcaEstimate::unscaled(const Eigen::Vector3d& v) const {
    Eigen::Vector3d xi;
    for (int c = 0; c < 3; ++c) {
        const Eigen::Index col = 3 * i + c;
        xi(c) = v(c) / w(col) * sd(col) + mean(col);
    }
    return xi;
}

// g <- I + g, factorized; false where that system is ill-conditioned.
bool PcaEstimate::factorized() {
    Eigen::MatrixXd& g = buf.g;
    Eigen::LLT<Eigen::MatrixXd, Eigen::Lower>& llt = buf.llt;
    g.diagonal().array() += 1.0;
    llt.compute(g);
    return llt.info() == Eigen::Success && llt.matrixLLT().diagonal().minCoeff() > 1e-3;
}

// A and b for the unobserved set in miss: `pr` the projection P of marker
// i, `col_scale` its weights over the scales.
void fit_affine(PcaEstimate& est, PcaAffine& fit, const Eigen::MatrixXd& pr, const Eigen::RowVectorXd& col_scale) {
    const std::vector<Eigen::Index>& miss = est.buf.miss;
    Eigen::MatrixXd& g = est.buf.g;
    const Eigen::Index nmiss = est.nmiss, mm = est.mm;
    const int i = est.i;
    // P's unobserved rows are its columns (P is symmetric), contiguous.
    g.resize(nmiss, nmiss);
    for (Eigen::Index r = 0; r < nmiss; ++r)
        for (Eigen::Index q = 0; q < nmiss; ++q)
            g(q, r) = -pr(miss[static_cast<std::size_t>(q)], miss[static_cast<std::size_t>(r)]);
    fit.ok = est.factorized();
    if (!fit.ok) return;
    // G is symmetric: the target's rows of G^-1 are the columns G^-1 E.
    Eigen::MatrixXd e = Eigen::MatrixXd::Zero(nmiss, 3);
    for (int c = 0; c < 3; ++c) e(est.at_target + c, c) = 1.0;
    const Eigen::MatrixXd rows = est.buf.llt.solve(e);  // nmiss by 3
    // A = rows^T P[miss, :], one row of P at a time (a handful of rows: no
    // product kernel's packing), in the order of the sum (combine_rows).
    fit.a.resize(3, 3 * mm);
    std::vector<const double*>& p_rows = est.buf.p_rows;
    p_rows.resize(static_cast<std::size_t>(nmiss));
    for (Eigen::Index r = 0; r < nmiss; ++r)
        p_rows[static_cast<std::size_t>(r)] = pr.col(miss[static_cast<std::size_t>(r)]).data();
    combine_rows(static_cast<std::size_t>(3 * mm), static_cast<std::size_t>(nmiss), rows.data(), p_rows.data(),
                 fit.a.row(0).data(), fit.a.row(1).data(), fit.a.row(2).data());
    for (const Eigen::Index r : miss) fit.a.col(r).setZero();
    for (int c = 0; c < 3; ++c) {
        fit.a.row(c).array() *= col_scale.array();
        fit.a.row(c) *= est.sd(3 * i + c) / est.w(3 * i + c);
    }
    fit.b = est.mean.segment<3>(3 * i).transpose() - fit.a * est.mean.transpose();
}

// With every component solved for, the solution is linear in x: xi = A x + b,
// where A = D_i [(I - P[miss, miss])^-1]_target P[miss, obs] D_obs^-1
// (3 by 3M, 0 at the unobserved columns; D the standardization and
// weighting) depends only on which markers are unobserved. A gap fills
// frame after frame with the same ones, so A and b are kept per thread
// (keyed by model, marker and unobserved set), and each estimate is three
// dot products. `model` is the model's id.
Eigen::Vector3d estimate_affine(PcaEstimate& est, std::uint64_t model, const Eigen::MatrixXd& pr,
                                const Eigen::RowVectorXd& col_scale) {
    const std::vector<Eigen::Index>& miss = est.buf.miss;
    const int i = est.i;
    std::uint64_t key = model * 0x9E3779B97F4A7C15ull ^ static_cast<std::uint64_t>(i);
    for (const Eigen::Index r : miss) key = (key ^ static_cast<std::uint64_t>(r)) * 0x100000001B3ull;
    // One cache for every model (owner 0: the stabilized and the plain
    // model are asked in turn, and an owner's cache is emptied when
    // another asks); the model is in the key instead.
    auto& cache = factor_cache<PcaAffine>(
            0, std::clamp<std::size_t>((8u << 20) / (72 * static_cast<std::size_t>(est.mm)), 64, 4096));
    PcaAffine* fit = nullptr;
    if (const auto it = cache.find(key);
        it != cache.end() && it->second.model == model && it->second.target == i && it->second.miss == miss)
        fit = &it->second;
    if (!fit) {
        fit = &cache[key];
        fit->model = model;
        fit->target = i;
        fit->miss = miss;
        fit_affine(est, *fit, pr, col_scale);
    }
    Eigen::Vector3d xi;
    if (fit->ok) {
        for (int c = 0; c < 3; ++c) xi(c) = fit->a.row(c).dot(est.buf.x) + fit->b(c);
    } else {
        est.standardize();
        est.by_qr();
        xi = est.unscaled(est.yi);
    }
    return xi;
}

// Where fewer coordinates are observed than the basis has components: the
// m by m solve on the first kk of them, or the QR where it is ill-conditioned.
Eigen::Vector3d estimate_by_projection(PcaEstimate& est) {
    PcaBuffers& buf = est.buf;
    const Eigen::MatrixXd& vt = est.vt;
    const Eigen::Index kk = est.kk, nmiss = est.nmiss;
    Eigen::MatrixXd &g = buf.g, &u = buf.u;
    est.standardize();
    u.resize(kk, nmiss);
    for (Eigen::Index r = 0; r < nmiss; ++r) u.col(r) = vt.col(buf.miss[static_cast<std::size_t>(r)]).head(kk);
    buf.z.noalias() = u.transpose() * (vt.topRows(kk) * buf.y);
    g.noalias() = -u.transpose() * u;
    if (est.factorized()) {
        buf.sol = buf.llt.solve(buf.z);
        est.yi = buf.sol.segment<3>(est.at_target);
    } else {
        est.by_qr();
    }
    return est.unscaled(est.yi);
}

}  // namespace

bool GlobalPca::predict(int i, const double* p, Eigen::Vector3d* out) const {
    if (!ok_) return false;
    const Eigen::Index mm = mean_pose_.cols();
    Eigen::Matrix3d rot = frame_rot_;
    Eigen::Vector3d tr = frame_tr_;
    if (stabilize_ && !fit_to_pose(p, mean_pose_, &rot, &tr, i)) return false;
    // The thread's buffers, looked up once (in a shared library each lookup is a call).
    thread_local PcaBuffers tls;
    PcaEstimate est(basis_[i], weight_[i], mean_, sd_, i, mm, tls);
    est.observe(p, rot, tr);
    const Eigen::Index n_obs = 3 * mm - static_cast<Eigen::Index>(est.buf.miss.size());
    est.kk = std::min<Eigen::Index>(est.vt.rows(), n_obs - 1);
    if (est.kk < 1) return false;
    // Least squares for the coefficients c on the observed rows of the
    // basis V (kk by 3M), then y = V^T c at the target's rows. V's rows are
    // orthonormal, so the normal matrix is I - U U^T, U = V at the m
    // unobserved coordinates (the target's among them), and by Woodbury
    // y = s at the target, where (I - U^T U) s = U^T V y. With the
    // projection P = V^T V (kept per marker), U^T U = P[miss, miss] and
    // U^T V y = P[miss, :] y: an m by m solve from m rows of P, whatever
    // the rest of the frame holds. Unless the unobserved rows carry a
    // component that system is well conditioned; where they do, the
    // pivoted QR of the observed rows decides.
    est.nmiss = static_cast<Eigen::Index>(est.buf.miss.size());
    const Eigen::Vector3d xi =
            est.kk == est.vt.rows() ? estimate_affine(est, id_, proj_[i], col_scale_[i]) : estimate_by_projection(est);
    *out = rot.transpose() * (xi - tr);
    return true;
}

void fill_gloersen(const Take& in, Take& out, const MarkerMesh& mesh, const std::vector<int>& cols,
                   const std::vector<std::uint8_t>& blocked_sample) {
    const GlobalPca model(in, cols, mesh, GlobalPcaFrame::kLab);
    if (!model.ok()) return;
    const std::size_t nm = in.num_markers();
    std::vector<double> pos;
    for (std::size_t f = 0; f < in.num_frames(); ++f) {
        detail::gather_frame(in, cols, f, pos);
        for (std::size_t i = 0; i < cols.size(); ++i) {
            if (in.present(f, cols[i]) || blocked_sample[f * nm + cols[i]]) continue;
            Eigen::Vector3d p;
            if (!model.predict(static_cast<int>(i), pos.data(), &p)) continue;
            out.at(f, cols[i]) = p;
            out.flags()[f * nm + cols[i]] = kFilled;
        }
    }
}

}  // namespace detail
}  // namespace facecap_pcl
