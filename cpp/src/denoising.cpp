// SPDX-License-Identifier: MIT
// facecap_pcl: local-coordinate denoising.
#include "facecap_pcl/denoising.h"

#include <omp.h>

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <stdexcept>

#include "facecap_pcl/local_coords.h"

namespace facecap_pcl {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

struct Biquad {
    double b0, b1, b2, a1, a2;
};

// Butterworth low-pass as cascaded biquads (bilinear transform with
// pre-warping; the same poles as scipy.signal.butter).
std::vector<Biquad> butterworth_sections(double rate, double cutoff, int order) {
    std::vector<Biquad> sos;
    const double w0 = 2.0 * M_PI * cutoff / rate;
    const double cw = std::cos(w0), sw = std::sin(w0);
    for (int k = 0; k < order / 2; ++k) {
        const double q = 1.0 / (2.0 * std::cos(M_PI * (2.0 * k + 1.0) / (2.0 * order)));
        const double alpha = sw / (2.0 * q), a0 = 1.0 + alpha;
        sos.push_back({(1.0 - cw) / 2.0 / a0, (1.0 - cw) / a0, (1.0 - cw) / 2.0 / a0,
                       -2.0 * cw / a0, (1.0 - alpha) / a0});
    }
    return sos;
}

// One pass of the cascade over `x` in place, each section started in its
// steady state for a constant input x[0] (scipy's sosfilt_zi * x[0]).
void sos_pass(const std::vector<Biquad>& sos, std::vector<double>& x) {
    if (x.empty()) return;
    double in0 = x[0];
    for (const Biquad& s : sos) {
        // Transposed direct form II; low-pass DC gain is 1, so y = x0 at rest.
        double z2 = (s.b2 - s.a2) * in0;
        double z1 = (s.b1 - s.a1) * in0 + z2;
        for (double& v : x) {
            const double in = v, y = s.b0 * in + z1;
            z1 = s.b1 * in - s.a1 * y + z2;
            z2 = s.b2 * in - s.a2 * y;
            v = y;
        }
        in0 = x[0];
    }
}

void filtfilt_run(const std::vector<Biquad>& sos, const double* x, std::size_t n, double* y) {
    // scipy's default padlen for sosfiltfilt: 3 * (2 * sections + 1).
    const std::size_t pad = std::min<std::size_t>(3 * (2 * sos.size() + 1), n - 1);
    std::vector<double> e(n + 2 * pad);
    for (std::size_t i = 0; i < pad; ++i) {
        e[i] = 2.0 * x[0] - x[pad - i];
        e[pad + n + i] = 2.0 * x[n - 1] - x[n - 2 - i];
    }
    std::copy(x, x + n, e.begin() + static_cast<std::ptrdiff_t>(pad));
    sos_pass(sos, e);
    std::reverse(e.begin(), e.end());
    sos_pass(sos, e);
    std::reverse(e.begin(), e.end());
    std::copy_n(e.begin() + static_cast<std::ptrdiff_t>(pad), n, y);
}

}  // namespace

std::vector<double> butterworth_filtfilt(const std::vector<double>& x, double rate, double cutoff_hz,
                                         int order) {
    if (!(cutoff_hz > 0.0) || !(cutoff_hz < rate / 2.0))
        throw std::invalid_argument("butterworth cutoff must lie in (0, rate/2) = (0, " +
                                    std::to_string(rate / 2.0) + ") Hz, got " + std::to_string(cutoff_hz));
    if (order < 2 || order > 8 || order % 2 != 0)
        throw std::invalid_argument("butterworth order must be 2, 4, 6 or 8, got " + std::to_string(order));
    const std::vector<Biquad> sos = butterworth_sections(rate, cutoff_hz, order);
    std::vector<double> y(x.size(), kNaN);
    std::size_t i = 0;
    while (i < x.size()) {
        if (!std::isfinite(x[i])) {
            ++i;
            continue;
        }
        std::size_t j = i;
        while (j < x.size() && std::isfinite(x[j])) ++j;
        if (j - i >= 2) filtfilt_run(sos, &x[i], j - i, &y[i]);
        else y[i] = x[i];
        i = j;
    }
    return y;
}

std::vector<double> smooth_series(const std::vector<double>& x, const std::string& kernel,
                                  int half_width, int savgol_order) {
    const std::ptrdiff_t n = static_cast<std::ptrdiff_t>(x.size()), k = half_width;
    std::vector<double> y(x.size(), kNaN);
    if (kernel == "mean") {
        // Prefix sums of the present values and their count: O(n) for any width.
        std::vector<double> sum(x.size() + 1, 0.0);
        std::vector<std::ptrdiff_t> cnt(x.size() + 1, 0);
        for (std::ptrdiff_t i = 0; i < n; ++i) {
            const bool ok = std::isfinite(x[i]);
            sum[i + 1] = sum[i] + (ok ? x[i] : 0.0);
            cnt[i + 1] = cnt[i] + ok;
        }
        for (std::ptrdiff_t i = 0; i < n; ++i) {
            const std::ptrdiff_t a = std::max<std::ptrdiff_t>(0, i - k), b = std::min(n, i + k + 1);
            const std::ptrdiff_t c = cnt[b] - cnt[a];
            if (c > 0) y[i] = (sum[b] - sum[a]) / static_cast<double>(c);
        }
        return y;
    }
    if (kernel == "gaussian") {
        const double sigma = std::max(0.5, k / 2.0);
        std::vector<double> w(static_cast<std::size_t>(k) + 1);
        for (std::ptrdiff_t t = 0; t <= k; ++t) w[t] = std::exp(-0.5 * (t / sigma) * (t / sigma));
        for (std::ptrdiff_t i = 0; i < n; ++i) {
            double s = 0.0, ws = 0.0;
            for (std::ptrdiff_t t = -k; t <= k; ++t) {
                const std::ptrdiff_t j = i + t;
                if (j < 0 || j >= n || !std::isfinite(x[j])) continue;
                s += w[std::abs(t)] * x[j];
                ws += w[std::abs(t)];
            }
            if (ws > 0.0) y[i] = s / ws;
        }
        return y;
    }
    if (kernel == "savgol") {
        const int deg = std::max(0, savgol_order);
        Eigen::MatrixXd a;
        Eigen::VectorXd b;
        for (std::ptrdiff_t i = 0; i < n; ++i) {
            int present = 0;
            for (std::ptrdiff_t t = -k; t <= k; ++t) {
                const std::ptrdiff_t j = i + t;
                present += j >= 0 && j < n && std::isfinite(x[j]);
            }
            if (present == 0) continue;
            const int d = std::min(deg, present - 1);
            a.resize(present, d + 1);
            b.resize(present);
            int r = 0;
            for (std::ptrdiff_t t = -k; t <= k; ++t) {
                const std::ptrdiff_t j = i + t;
                if (j < 0 || j >= n || !std::isfinite(x[j])) continue;
                double p = 1.0;
                for (int c = 0; c <= d; ++c, p *= static_cast<double>(t)) a(r, c) = p;
                b(r++) = x[j];
            }
            // The fitted polynomial at t = 0 is its constant term.
            y[i] = a.colPivHouseholderQr().solve(b)(0);
        }
        return y;
    }
    throw std::invalid_argument("unknown smoothing kernel '" + kernel + "'");
}

DenoiseResult denoise(const Take& take, const MarkerMesh* mesh_in, const DenoiseOptions& o,
                      const ProgressFn& progress) {
    const std::string& kernel = o.kernel;
    if (kernel != "mean" && kernel != "gaussian" && kernel != "savgol" && kernel != "butterworth" &&
        kernel != "butterworth_global")
        throw std::invalid_argument("unknown denoise kernel '" + kernel +
                                    "' (expected mean, gaussian, savgol, butterworth or butterworth_global)");
    if (!(o.half_width_s >= 0.0)) throw std::invalid_argument("half_width_s must be >= 0");
    check_coordinates(take, "denoise");
    DenoiseResult result{take, {}};
    Take& out = result.take;
    DenoiseReport& rep = result.report;
    rep.kernel = kernel;
    const std::size_t nf = take.num_frames(), nm = take.num_markers();
    rep.half_width_frames = static_cast<int>(std::lround(o.half_width_s * take.rate()));
    const int k = rep.half_width_frames;
    rep.cutoff_hz = o.cutoff_hz > 0.0 ? o.cutoff_hz : 0.443 * take.rate() / (2.0 * k + 1.0);
    const bool butter = kernel == "butterworth" || kernel == "butterworth_global";
    if (!butter) rep.cutoff_hz = 0.443 * take.rate() / (2.0 * k + 1.0);
    if (nf == 0 || (k == 0 && !butter)) return result;
    auto smooth = [&](const std::vector<double>& s) {
        return butter ? butterworth_filtfilt(s, take.rate(), rep.cutoff_hz, o.butterworth_order)
                      : smooth_series(s, kernel, k, o.savgol_order);
    };
    // Bad filter settings throw here, before any parallel region.
    if (butter) (void)butterworth_filtfilt({0.0, 0.0}, take.rate(), rep.cutoff_hz, o.butterworth_order);
    std::vector<double> series(nf), smoothed;
    if (kernel == "butterworth_global") {
        for (std::size_t m = 0; m < nm; ++m)
            for (int c = 0; c < 3; ++c) {
                for (std::size_t f = 0; f < nf; ++f) series[f] = take.at(f, m)(c);
                smoothed = smooth(series);
                for (std::size_t f = 0; f < nf; ++f)
                    if (take.present(f, m)) out.at(f, m)(c) = smoothed[f];
            }
        for (std::size_t f = 0; f < nf; ++f)
            for (std::size_t m = 0; m < nm; ++m)
                if (take.present(f, m)) out.flags()[f * nm + m] |= kFiltered, ++rep.filtered;
        return result;
    }
    if (o.iterations < 1) throw std::invalid_argument("iterations must be at least 1");
    std::optional<MarkerMesh> own;
    if (!mesh_in) own = MarkerMesh::from_take(take);
    const MarkerMesh& mesh = mesh_in ? *mesh_in : *own;
    const std::vector<int> cols = mesh_to_take_columns(mesh, take);
    const std::size_t mm = cols.size();
    const LocalPredictor pred(mesh, parse_frame_method(o.frame_method), parse_weighting(o.weighting));
    // cap: the captured positions in mesh order (spikes become NaN); cur: the
    // positions the neighbors' estimates are taken from in this round.
    std::vector<double> cap(nf * mm * 3), cur, phat(nf * mm * 3, kNaN), d(nf * mm * 3, kNaN);
    std::vector<double> pos;
    for (std::size_t f = 0; f < nf; ++f) {
        gather_frame(take, cols, f, pos);
        std::copy(pos.begin(), pos.end(), cap.begin() + static_cast<std::ptrdiff_t>(f * mm * 3));
    }
    cur = cap;
    // The head's rotation per frame (all present markers onto the reference).
    // d is smoothed, and spikes are judged, in the head's axes: averaging d
    // in global axes while the head turns would shrink it, and the clean
    // would depend on how the head moved.
    const int threads = o.threads > 0 ? o.threads : omp_get_max_threads();
    std::vector<Eigen::Matrix3d> head(nf, Eigen::Matrix3d::Identity());
#pragma omp parallel for schedule(static) num_threads(threads)
    for (std::size_t f = 0; f < nf; ++f) {
        std::vector<int> ids;
        for (std::size_t i = 0; i < mm; ++i)
            if (finite3(&cap[(f * mm + i) * 3])) ids.push_back(static_cast<int>(i));
        if (ids.size() < 3) continue;
        Eigen::Matrix3Xd src(3, ids.size()), dst(3, ids.size());
        for (std::size_t k = 0; k < ids.size(); ++k) {
            src.col(k) = mesh.reference().row(ids[k]).transpose();
            dst.col(k) = Eigen::Map<const Eigen::Vector3d>(&cap[(f * mm + ids[k]) * 3]);
        }
        const Eigen::Matrix4d t = Eigen::umeyama(src, dst, false);
        if (t.allFinite()) head[f] = t.topLeftCorner<3, 3>();
    }
    std::vector<std::uint8_t> spike(nf * mm, 0);
    // Eq. 4 for every present sample of frame f: d = p - p^ (p^ from the neighbors only).
    // in_frames: the neighbors' rotations fitted with the marker itself among
    // their neighbors (DenoiseOptions::target_in_frames); spikes are always
    // judged without it, where a spike cannot pull its own estimate.
    auto compute_frame = [&](std::size_t f, bool in_frames) {
        const double* cf = &cur[f * mm * 3];
        thread_local std::vector<double> est;
        thread_local std::vector<int> count;
        thread_local std::vector<std::uint8_t> want;
        est.resize(mm * 3);
        count.resize(mm);
        want.resize(mm);
        for (std::size_t i = 0; i < mm; ++i) want[i] = take.present(f, cols[i]);
        pred.predict_all(cf, est.data(), count.data(), want.data(), in_frames);
        for (std::size_t i = 0; i < mm; ++i) {
            double* ph = &phat[(f * mm + i) * 3];
            double* di = &d[(f * mm + i) * 3];
            ph[0] = ph[1] = ph[2] = di[0] = di[1] = di[2] = kNaN;
            if (!want[i] || count[i] < o.min_neighbors) continue;
            const Eigen::Map<const Eigen::Vector3d> p(&est[3 * i]);
            const Eigen::Vector3d local =
                    head[f].transpose() * (Eigen::Map<const Eigen::Vector3d>(&cap[(f * mm + i) * 3]) - p);
            for (int c = 0; c < 3; ++c) {
                ph[c] = p(c);
                di[c] = local(c);  // in the head's axes; NaN for a spike
            }
        }
    };
    auto compute_all = [&](const std::vector<std::uint8_t>* only, bool in_frames) {
#pragma omp parallel for schedule(static) num_threads(threads)
        for (std::size_t f = 0; f < nf; ++f)
            if (!only || (*only)[f]) compute_frame(f, in_frames);
    };
    compute_all(nullptr, o.target_in_frames && !o.reject_spikes);
    if (o.reject_spikes) {
        const int w = std::max(k, 2);
        // d is judged in the reference pose's principal axes: a per-axis
        // median is not rotation-equivariant, and in these axes (which turn
        // with the capture, up to a sign per axis, which the median keeps)
        // the verdict does not depend on how the capture was oriented.
        Eigen::Matrix3d canon = Eigen::Matrix3d::Identity();
        {
            const RowMatrixX3d& ref = mesh.reference();
            const Eigen::RowVector3d mean = ref.colwise().mean();
            const Eigen::Matrix3d cov = (ref.rowwise() - mean).transpose() * (ref.rowwise() - mean);
            const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
            if (eig.info() == Eigen::Success) canon = eig.eigenvectors().transpose();
        }
        auto canonical = [&](std::size_t f, std::size_t i) {
            return Eigen::Vector3d(canon * Eigen::Map<const Eigen::Vector3d>(&d[(f * mm + i) * 3]));
        };
        // A suspect: |d - temporal median of d| (the sample itself left out)
        // beyond the marker's robust limit.
        struct Suspect {
            std::size_t i = 0, f = 0;
            double size = 0.0, limit = 0.0;
            Eigen::Vector3d median = Eigen::Vector3d::Zero();
        };
        std::vector<std::vector<Suspect>> suspects(mm);
#pragma omp parallel for schedule(dynamic) num_threads(threads)
        for (std::size_t i = 0; i < mm; ++i) {
            std::vector<double> r(nf, kNaN), window;
            std::vector<Eigen::Vector3d> median(nf, Eigen::Vector3d::Zero());
            for (std::size_t f = 0; f < nf; ++f) {
                if (!std::isfinite(d[(f * mm + i) * 3])) continue;
                const Eigen::Vector3d di = canonical(f, i);
                double dev2 = 0.0;
                for (int c = 0; c < 3 && std::isfinite(dev2); ++c) {
                    window.clear();
                    for (std::ptrdiff_t t = -w; t <= w; ++t) {
                        const std::ptrdiff_t g = static_cast<std::ptrdiff_t>(f) + t;
                        if (g < 0 || g >= static_cast<std::ptrdiff_t>(nf) || t == 0) continue;
                        if (!std::isfinite(d[(g * mm + i) * 3])) continue;
                        window.push_back(canonical(static_cast<std::size_t>(g), i)(c));
                    }
                    if (window.size() < 2) {
                        dev2 = kNaN;
                        break;
                    }
                    // The true median (the mean of the middle two for an even count):
                    // it changes sign with the axis, which a plain pick would not.
                    const std::size_t half = window.size() / 2;
                    std::nth_element(window.begin(), window.begin() + static_cast<std::ptrdiff_t>(half), window.end());
                    median[f](c) = window[half];
                    if (window.size() % 2 == 0)
                        median[f](c) = 0.5 * (median[f](c) + *std::max_element(
                                window.begin(), window.begin() + static_cast<std::ptrdiff_t>(half)));
                    dev2 += (di(c) - median[f](c)) * (di(c) - median[f](c));
                }
                r[f] = std::sqrt(dev2);
            }
            std::vector<double> valid;
            for (double v : r)
                if (std::isfinite(v)) valid.push_back(v);
            if (valid.size() < 10) continue;
            std::nth_element(valid.begin(), valid.begin() + valid.size() / 2, valid.end());
            // The median of a 3-D Gaussian's norm (Maxwell) is 1.5382 sigma.
            const double sigma = valid[valid.size() / 2] / 1.5382;
            const double limit = std::max(o.spike_z * sigma, o.spike_min * mesh.mean_edge_length());
            for (std::size_t f = 0; f < nf; ++f)
                if (std::isfinite(r[f]) && r[f] > limit) suspects[i].push_back({i, f, r[f], limit, median[f]});
        }
        // A spike also throws off its neighbors' estimates, and so their d:
        // per frame, the worst suspect (relative to its limit) is a spike; it
        // is taken out, the frame recomputed, and the other suspects judged
        // again, until none is left. Frames are independent: in parallel.
        std::vector<std::vector<Suspect>> in_frame(nf);
        for (std::size_t i = 0; i < mm; ++i)
            for (const Suspect& sp : suspects[i]) in_frame[sp.f].push_back(sp);
        std::vector<std::size_t> frames;
        for (std::size_t f = 0; f < nf; ++f)
            if (!in_frame[f].empty()) frames.push_back(f);
        std::vector<std::vector<Suspect>> accepted(frames.size());
#pragma omp parallel for schedule(dynamic) num_threads(threads)
        for (std::size_t q = 0; q < frames.size(); ++q) {
            const std::size_t f = frames[q];
            std::vector<Suspect> left = in_frame[f];
            while (!left.empty()) {
                const auto worst = std::max_element(left.begin(), left.end(), [](const Suspect& a, const Suspect& b) {
                    return a.size / a.limit < b.size / b.limit || (a.size / a.limit == b.size / b.limit && a.i > b.i);
                });
                const Suspect sp = *worst;
                left.erase(worst);
                accepted[q].push_back(sp);
                for (int c = 0; c < 3; ++c) cap[(f * mm + sp.i) * 3 + c] = cur[(f * mm + sp.i) * 3 + c] = kNaN;
                if (left.empty()) break;
                compute_frame(f, false);
                std::vector<Suspect> still;
                for (Suspect s2 : left) {
                    if (!std::isfinite(d[(f * mm + s2.i) * 3])) continue;
                    s2.size = (canonical(f, s2.i) - s2.median).norm();
                    if (s2.size > s2.limit) still.push_back(s2);
                }
                left.swap(still);
            }
        }
        std::vector<std::uint8_t> dirty(nf, 0);
        std::vector<std::vector<Spike>> found(mm);
        for (std::size_t q = 0; q < frames.size(); ++q)
            for (const Suspect& sp : accepted[q]) {
                spike[sp.f * mm + sp.i] = 1;
                dirty[sp.f] = 1;
                found[sp.i].push_back({take.names()[cols[sp.i]], sp.f, sp.size, false});
            }
        // Reported in marker order, then frame order.
        for (std::size_t i = 0; i < mm; ++i)
            for (const Spike& sp : found[i]) rep.spikes.push_back(sp);
        // Without the spikes, the neighbors' estimates at those frames change;
        // the rounds' frames may hold the marker itself.
        if (o.target_in_frames) compute_all(nullptr, true);
        else compute_all(&dirty, false);
    }
    // Eqs. 5-6, repeated: smooth d over time and put it back on the estimate.
    std::vector<double> dbar(nf * mm * 3, kNaN), prev_phat, prev_dbar;
    double last_change = std::numeric_limits<double>::infinity();
    ProgressTicker ticker(progress, "denoise", static_cast<std::size_t>(o.iterations) * nf);
    for (int round = 0; round < o.iterations; ++round) {
        ticker.tick(static_cast<std::size_t>(round) * nf);
        if (round > 0) compute_all(nullptr, o.target_in_frames);
#pragma omp parallel for schedule(dynamic) num_threads(threads)
        for (std::size_t i = 0; i < mm; ++i)
            for (int c = 0; c < 3; ++c) {
                std::vector<double> series(nf);
                for (std::size_t f = 0; f < nf; ++f) series[f] = d[(f * mm + i) * 3 + c];
                std::vector<double> smoothed = smooth(series);
                if (kernel == "butterworth") {
                    // filtfilt leaves spike frames (NaN) empty: bridge them from the run ends.
                    const std::vector<double> bridge = smooth_series(series, "mean", std::max(k, 2));
                    for (std::size_t f = 0; f < nf; ++f)
                        if (!std::isfinite(smoothed[f])) smoothed[f] = bridge[f];
                }
                for (std::size_t f = 0; f < nf; ++f) dbar[(f * mm + i) * 3 + c] = smoothed[f];
            }
        std::vector<double> next = cur;
        // Per-frame sums, added in frame order: the same for any thread count.
        std::vector<double> change_of(nf, 0.0);
        std::vector<std::size_t> changed_of(nf, 0);
#pragma omp parallel for schedule(static) num_threads(threads)
        for (std::size_t f = 0; f < nf; ++f)
            for (std::size_t i = 0; i < mm; ++i) {
                if (!take.present(f, cols[i])) continue;
                const double* ph = &phat[(f * mm + i) * 3];
                const double* db = &dbar[(f * mm + i) * 3];
                double* nx = &next[(f * mm + i) * 3];
                const double* cu = &cur[(f * mm + i) * 3];
                if (!std::isfinite(ph[0]) || !std::isfinite(db[0])) continue;
                const Eigen::Vector3d back = head[f] * Eigen::Map<const Eigen::Vector3d>(db);
                for (int c = 0; c < 3; ++c) {
                    nx[c] = ph[c] + back(c);
                    if (std::isfinite(cu[c])) change_of[f] += (nx[c] - cu[c]) * (nx[c] - cu[c]);
                }
                ++changed_of[f];
            }
        double change = 0.0;
        std::size_t changed = 0;
        for (std::size_t f = 0; f < nf; ++f) change += change_of[f], changed += changed_of[f];
        // Each round's update must shrink: where the neighbor extrapolation of
        // a mesh amplifies some mode, the rounds would diverge. Stop there and
        // keep the previous round (its estimates and smoothed d, too).
        change = changed ? std::sqrt(change / static_cast<double>(changed)) : 0.0;
        if (round >= 2 && change > last_change) {
            phat.swap(prev_phat);
            dbar.swap(prev_dbar);
            break;
        }
        last_change = change;
        prev_phat = phat;
        prev_dbar = dbar;
        cur.swap(next);
        rep.iterations = round + 1;
    }
    for (std::size_t f = 0; f < nf; ++f)
        for (std::size_t i = 0; i < mm; ++i) {
            const std::size_t m = cols[i];
            if (!take.present(f, m)) continue;
            const double* ph = &phat[(f * mm + i) * 3];
            const double* db = &dbar[(f * mm + i) * 3];
            const bool is_spike = spike[f * mm + i];
            if (!std::isfinite(ph[0]) || !std::isfinite(db[0])) {
                if (is_spike) {
                    out.at(f, m).setConstant(kNaN);
                    out.flags()[f * nm + m] = 0;
                } else {
                    ++rep.unfiltered;
                }
                continue;
            }
            for (int c = 0; c < 3; ++c) out.at(f, m)(c) = cur[(f * mm + i) * 3 + c];
            std::uint8_t& fl = out.flags()[f * nm + m];
            fl = static_cast<std::uint8_t>(is_spike ? (kFilled | kFiltered) : (fl | kFiltered));
            ++rep.filtered;
        }
    for (Spike& s : rep.spikes) {
        s.refilled = out.present(s.frame, take.marker_index(s.marker));
        ++rep.spikes_removed;
    }
    return result;
}

}  // namespace facecap_pcl
