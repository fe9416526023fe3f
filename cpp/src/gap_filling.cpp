// SPDX-License-Identifier: MIT
// facecap_pcl: gap filling.
#include "facecap_pcl/gap_filling.h"

#include <omp.h>

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <iterator>
#include <limits>
#include <optional>
#include <stdexcept>

#include "detail/carried_offset.h"
#include "detail/enum_names.h"
#include "detail/fill_models.h"
#include "detail/frame_gather.h"
#include "detail/gap_filling.h"
#include "detail/gaps.h"
#include "detail/rotations.h"
#include "facecap_pcl/local_coords.h"

namespace facecap_pcl {
namespace {

// The estimators "local" weighs, in the order of its weights.
enum Estimator : int {
    kNeutral,         // the neutral-reference local estimate (Eq. 3, fit frames, residual weights)
    kLocalPca,        // PCA on local coordinates (Park & Hodgins 2006)
    kGlobalPcaHead,   // PCA of the whole marker set in the head's frame
    kGlobalPcaPlain,  // the same on the frames as they are (Gløersen & Federolf 2016), in the reference pose's axes
    kRigidCarry,      // the mesh neighbours carry the gap's end samples rigidly
    kTemporal,        // cubic Hermite interpolation between the gap's ends
    kDonorPattern,    // the donor of steadiest offset carries them by translation
    kRigidDonors,     // the most rigidly attached markers carry them rigidly
    kEstimators
};
// Their names in FilledGap::estimators, in Estimator's order.
constexpr const char* kEstimatorNames[kEstimators] = {"neutral",     "local_pca", "global_pca_head", "global_pca_plain",
                                                      "rigid_carry", "temporal",  "donor_pattern",   "rigid_donors"};
// The estimators built on the gap's end samples (exact there: d = 0 at the
// ends); the others depend on the frame alone.
constexpr bool anchored(int k) { return k >= kRigidCarry; }
// The estimators that take only the frame's captured markers (a fill passes
// its error on); the others take the markers filled before as captured.
constexpr bool sees_captured_only(int k) {
    return k == kGlobalPcaHead || k == kGlobalPcaPlain || k == kDonorPattern || k == kRigidDonors;
}
using Mix = std::array<double, kEstimators>;
Mix only(Estimator k) {
    Mix w{};
    w[k] = 1.0;
    return w;
}
// The longest gap the calibration simulates beside a real one (s): as long
// as the captured runs there allow, up to the real gap's length. On random
// gaps in every real take, 5 s did better than 2, 4 or 10 s.
constexpr double kLongestSimulatedGapS = 5.0;
// How many donors each marker's rankings keep, and how many of the rigidly
// attached ones a rigid carry fits (at least 3 of them present).
constexpr std::size_t kRankedDonors = 8, kRigidDonorsFitted = 5;

// The second moments E[e_k . e_l] of the estimators' errors on a gap's
// calibration frames (NaN where a pair was never checked together).
using ErrorMoments = Eigen::Matrix<double, kEstimators, kEstimators>;

// The sums behind the moments, on the simulated gap on one side of a real one.
struct SideMoments {
    ErrorMoments sum = ErrorMoments::Zero(), count = ErrorMoments::Zero();
    void add(int k, int l, double v) {
        sum(k, l) += v, count(k, l) += 1.0;
        if (k != l) sum(l, k) += v, count(l, k) += 1.0;
    }
    bool empty() const { return count.maxCoeff() == 0.0; }
    ErrorMoments moments() const {
        ErrorMoments m = ErrorMoments::Constant(std::numeric_limits<double>::quiet_NaN());
        for (int k = 0; k < kEstimators; ++k)
            for (int l = 0; l < kEstimators; ++l)
                if (count(k, l) > 0.0) m(k, l) = sum(k, l) / count(k, l);
        return m;
    }
};

// Weights summing to 1 of the combination of least mean squared error, with
// the errors' moments `m` over the estimators that were checked (`have` and
// a finite moment): w proportional to C^-1 1, C the moments with their off-
// diagonal part scaled by `trust` (1: the moments as measured; 0: each
// estimator's own error alone, inverse-variance weights), `eps` added to
// the diagonal. An estimator of negative weight is dropped and the rest
// solved again, so each weight is >= 0. False where none was checked.
bool combination_weights(const ErrorMoments& m, const std::array<bool, kEstimators>& have, double eps, double trust,
                         Mix* w) {
    std::vector<int> kept;
    for (int k = 0; k < kEstimators; ++k)
        if (have[k] && std::isfinite(m(k, k))) kept.push_back(k);
    while (!kept.empty()) {
        const Eigen::Index n = static_cast<Eigen::Index>(kept.size());
        Eigen::MatrixXd c(n, n);
        for (Eigen::Index a = 0; a < n; ++a)
            for (Eigen::Index b = 0; b < n; ++b) {
                const double v = m(kept[static_cast<std::size_t>(a)], kept[static_cast<std::size_t>(b)]);
                c(a, b) = a == b ? v + eps : (std::isfinite(v) ? trust * v : 0.0);
            }
        const Eigen::VectorXd x = c.ldlt().solve(Eigen::VectorXd::Ones(n));
        Eigen::Index worst = 0;
        if (x.minCoeff(&worst) >= 0.0 && x.sum() > 0.0) {
            w->fill(0.0);
            for (Eigen::Index a = 0; a < n; ++a) (*w)[kept[static_cast<std::size_t>(a)]] = x(a) / x.sum();
            return true;
        }
        kept.erase(kept.begin() + worst);
    }
    return false;
}

// The mean squared error on moments `m` of the combination `w` (NaN where
// `m` lacks a pair the combination needs).
double combination_error(const ErrorMoments& m, const Mix& w) {
    double e = 0.0;
    for (int k = 0; k < kEstimators; ++k)
        for (int l = 0; l < kEstimators; ++l)
            if (w[k] > 0.0 && w[l] > 0.0) e += w[k] * w[l] * m(k, l);
    return e;
}

// The combination's weights from both sides' simulated gaps, with the trust
// in the estimators' co-variation that predicts one side best from the
// other (a few dozen frames measure how estimators co-vary less well than
// their own errors, and how much that is worth depends on the take). With
// one side only, or for a gap longer than the simulated ones (`longer`),
// inverse-variance weights (no trust), the safe choice: how estimators
// co-vary over a few seconds says little about a longer gap, where their
// errors drift apart (on 8-s gaps in the AnimFace takes, trusting it made
// the fill 7% worse).
bool cross_validated_weights(const std::array<SideMoments, 2>& sides, const std::array<bool, kEstimators>& have,
                             double eps, bool longer, Mix* w, ErrorMoments* pooled, double* chosen) {
    constexpr double kTrusts[] = {0.0, 0.25, 0.5};
    SideMoments both = sides[0];
    both.sum += sides[1].sum, both.count += sides[1].count;
    double trust = 0.0;
    if (!longer && !sides[0].empty() && !sides[1].empty()) {
        const ErrorMoments m0 = sides[0].moments(), m1 = sides[1].moments();
        double best = std::numeric_limits<double>::infinity();
        for (const double t : kTrusts) {
            Mix w0, w1;
            if (!combination_weights(m0, have, eps, t, &w0) || !combination_weights(m1, have, eps, t, &w1)) continue;
            const double e = combination_error(m1, w0) + combination_error(m0, w1);
            if (e < best) best = e, trust = t;  // NaN never wins
        }
    }
    *pooled = both.moments();
    *chosen = trust;
    return combination_weights(*pooled, have, eps, trust, w);
}

struct BlendGap {
    std::size_t first = 0, end = 0;  // [first, end)
    long e0 = -1, e1 = -1;           // the captured frames at its ends (-1: none)
    // The local deformation d at the ends where it could be measured.
    detail::CarriedOffset carry;
    Mix weight = only(kNeutral);  // by Estimator
    // "local": the calibration the weights come from (cross_validated_weights;
    // NaN for the other methods).
    ErrorMoments moments = ErrorMoments::Constant(std::numeric_limits<double>::quiet_NaN());
    double trust = 0.0;
    // "local": the RMS error the calibration predicts for the combination,
    // sqrt(combination_error(moments, weight)) (NaN for the other methods).
    double predicted_rms = std::numeric_limits<double>::quiet_NaN();
    double longer_by = 1.0;  // its length / the longest simulated gap's (kLongestSimulatedGapS), if > 1
};

std::size_t gap_limit(const Take& take, const GapFillOptions& o) {
    std::size_t limit = 0;
    if (o.max_gap_frames > 0) limit = static_cast<std::size_t>(o.max_gap_frames);
    if (o.max_gap_s > 0.0) {
        const auto s = static_cast<std::size_t>(std::floor(o.max_gap_s * take.rate() + 1e-9));
        limit = limit == 0 ? std::max<std::size_t>(s, 1) : std::min(limit, std::max<std::size_t>(s, 1));
    }
    return limit;
}

// max_edge_gap_s in frames (0: no limit).
std::size_t edge_gap_limit(const Take& take, const GapFillOptions& o) {
    if (!(o.max_edge_gap_s > 0.0)) return 0;
    return std::max<std::size_t>(1, static_cast<std::size_t>(std::floor(o.max_edge_gap_s * take.rate() + 1e-9)));
}

// An edge gap beyond the edge limit: extrapolated that far, a fill is a guess.
// A marker with no sample at all has no edge to extrapolate from either.
bool too_long_at_edge(const Gap& g, std::size_t edge_limit) {
    return edge_limit > 0 && !g.interior && g.length > edge_limit;
}

// Marker m at frame f, interpolated in time between the captured samples at
// frames a < f < b: linear, or cubic Hermite with tangents from the samples
// beyond a and b (the chord where those are missing).
// `here` (#F x #M, optional): which samples were captured, where `take` is
// being filled in place.
Eigen::Vector3d interpolate(const Take& take, std::size_t m, std::size_t a, std::size_t b, std::size_t f, bool spline,
                            const std::uint8_t* here = nullptr) {
    const Eigen::Vector3d p0 = take.at(a, m), p1 = take.at(b, m);
    const double h = static_cast<double>(b - a), t = (static_cast<double>(f) - static_cast<double>(a)) / h;
    if (!spline) return (1.0 - t) * p0 + t * p1;
    auto captured = [&](std::size_t g) { return here ? here[g * take.num_markers() + m] != 0 : take.present(g, m); };
    Eigen::Vector3d m0 = p1 - p0, m1 = p1 - p0;
    if (a >= 1 && captured(a - 1)) m0 = (p0 - take.at(a - 1, m)) * h;
    if (b + 1 < take.num_frames() && captured(b + 1)) m1 = (take.at(b + 1, m) - p1) * h;
    const double t2 = t * t, t3 = t2 * t;
    return (2 * t3 - 3 * t2 + 1) * p0 + (t3 - 2 * t2 + t) * m0 + (-2 * t3 + 3 * t2) * p1 + (t3 - t2) * m1;
}

void fill_temporal(const Take& in, Take& out, const std::vector<Gap>& gaps, bool spline,
                   const std::vector<bool>& blocked_gap) {
    for (std::size_t g = 0; g < gaps.size(); ++g) {
        const Gap& gap = gaps[g];
        if (!gap.interior || blocked_gap[g]) continue;
        const std::size_t m = gap.marker, a = gap.first - 1, b = gap.first + gap.length;
        for (std::size_t f = gap.first; f < b; ++f) {
            out.at(f, m) = interpolate(in, m, a, b, f, spline);
            out.flags()[f * out.num_markers() + m] = kFilled;
        }
    }
}

constexpr detail::EnumName<FillMethod> kFillMethodNames[] = {
        {FillMethod::kLocal, "local"},          {FillMethod::kLocalNeutral, "local_neutral"},
        {FillMethod::kPark2010, "park2010"},    {FillMethod::kPcaPh2006, "pca_ph2006"},
        {FillMethod::kPcaGlobal, "pca_global"}, {FillMethod::kPattern, "pattern"},
        {FillMethod::kRigid, "rigid"},          {FillMethod::kGloersen2016, "gloersen2016"},
        {FillMethod::kLinear, "linear"},        {FillMethod::kSpline, "spline"},
};

// The methods that fill a marker from its mesh neighbours in the same frame
// (local, local_neutral, park2010, pca_ph2006, pca_global): fill_from_neighbors.
// They fill a frame from that frame alone and from captured samples, so they
// can fill a take in place.
bool is_neighbor_based(FillMethod method) {
    switch (method) {
        case FillMethod::kLocal:
        case FillMethod::kLocalNeutral:
        case FillMethod::kPark2010:
        case FillMethod::kPcaPh2006:
        case FillMethod::kPcaGlobal: return true;
        case FillMethod::kPattern:
        case FillMethod::kRigid:
        case FillMethod::kGloersen2016:
        case FillMethod::kLinear:
        case FillMethod::kSpline: return false;
    }
    return false;
}

// The local frames a method's predictor fits, unless the options say.
FrameMethod frame_method_for(FillMethod method, const GapFillOptions& options) {
    if (!options.frame_method.empty()) return parse_frame_method(options.frame_method);
    return method == FillMethod::kPark2010 ? FrameMethod::kLipman : FrameMethod::kFit;
}

// How a method's predictor weighs the neighbours' estimates, unless the options say.
NeighborWeighting weighting_for(FillMethod method, const GapFillOptions& options) {
    if (!options.weighting.empty()) return parse_weighting(options.weighting);
    return method == FillMethod::kPark2010 || method == FillMethod::kPcaPh2006 ? NeighborWeighting::kUniform
                                                                               : NeighborWeighting::kResidual;
}

// A gap's ends (-1: none): the captured frames next to it.
struct Ends {
    long e0 = -1, e1 = -1;
};
using Errors = std::array<Eigen::Vector3d, kEstimators>;
using Flags = std::array<bool, kEstimators>;
using Counts = std::array<std::size_t, kEstimators>;

// The estimators of Estimator over one take, built once per fill: the local
// predictor, the PCA models and the donor rankings the method uses, and the
// estimate of a marker at a frame from any weighting of them.
// `take` may be the take being filled in place: `here` (#F x #M) says which
// samples were captured, and the estimators read `take` only there, or at
// the frame they estimate.
class EstimatorSet {
public:
    EstimatorSet(const Take& take, const std::vector<std::uint8_t>& here, const MarkerMesh& mesh,
                 const std::vector<int>& cols, const GapFillOptions& options, FillMethod method, int threads);
    EstimatorSet(const EstimatorSet&) = delete;  // the PCA on local coordinates points at pred_
    EstimatorSet& operator=(const EstimatorSet&) = delete;

    const LocalPredictor& predictor() const { return pred_; }
    // "local", the default method, which weighs every estimator.
    bool local() const { return method_ == FillMethod::kLocal; }
    // The estimators this take and method have (those "local" can weigh).
    const Flags& available() const { return have_; }
    // The weights of a method other than "local" (and of "local" before its calibration).
    Mix method_weight() const {
        return method_ == FillMethod::kPcaPh2006   ? only(kLocalPca)
               : method_ == FillMethod::kPcaGlobal ? only(kGlobalPcaHead)
                                                   : only(kNeutral);
    }
    // Only guards a zero variance (an estimator exact on the calibration frames).
    double eps() const { return eps_; }

    // The estimate of marker i from positions p at frame f with `weights`
    // (`gap`: the calibration they come from, if any); see the definition.
    bool estimate(int i, const double* p, std::size_t f, const Ends& ends, const Mix& weights, const BlendGap* gap,
                  Eigen::Vector3d* out_p) const;
    // truth - estimate at a captured frame f, with marker i taken out, for
    // each estimator of `want` alone; see the definition.
    void errors_at(std::size_t f, int i, const Ends& ends, const Flags& want, const std::vector<int>& hidden, Errors* d,
                   Flags* ok) const;

private:
    template <typename Move>
    bool carry_from_ends(std::size_t f, const Ends& ends, const Move& move, Eigen::Vector3d* out_p) const;
    bool usable_at(int k, const double* p, long e) const;
    bool rigid_move(int i, const double* p, std::size_t e, const std::vector<int>& donors, Eigen::Vector3d* q) const;
    bool rigid_carry(int i, const double* p, std::size_t f, const Ends& ends, Eigen::Vector3d* out_p) const;
    bool captured_donor(int k, const double* p, std::size_t f, const Ends& ends) const;
    bool rigid_donors(int i, const double* p, std::size_t f, const Ends& ends, Eigen::Vector3d* out_p) const;
    bool donor_pattern(int i, const double* p, std::size_t f, const Ends& ends, Eigen::Vector3d* out_p) const;
    bool temporal(int i, std::size_t f, const Ends& ends, Eigen::Vector3d* out_p) const;
    bool from_frame(Estimator k, int i, const double* p, std::size_t f, const Ends& ends,
                    const LocalPredictor::NeighborFits* fits, Eigen::Vector3d* out_p) const;

    const Take& take_;
    const std::vector<std::uint8_t>& here_;
    const MarkerMesh& mesh_;
    const std::vector<int>& cols_;
    const GapFillOptions& options_;
    const FillMethod method_;
    const std::size_t nm_, mm_;
    const LocalPredictor pred_;
    std::optional<detail::LocalPca> pca_;
    std::optional<detail::GlobalPca> gpca_, gpca_plain_;
    std::optional<detail::DonorRanking> donors_of_;
    Flags have_{};
    double eps_;
};

EstimatorSet::EstimatorSet(const Take& take, const std::vector<std::uint8_t>& here, const MarkerMesh& mesh,
                           const std::vector<int>& cols, const GapFillOptions& options, FillMethod method, int threads)
    : take_(take),
      here_(here),
      mesh_(mesh),
      cols_(cols),
      options_(options),
      method_(method),
      nm_(take.num_markers()),
      mm_(cols.size()),
      pred_(mesh, frame_method_for(method, options), weighting_for(method, options)),
      eps_(std::pow(1e-6 * mesh.mean_edge_length(), 2)) {
    const bool local = method == FillMethod::kLocal;
    if (local || method == FillMethod::kPcaPh2006) pca_.emplace(take, cols, pred_, threads);
    if (local || method == FillMethod::kPcaGlobal)
        gpca_.emplace(take, cols, mesh, detail::GlobalPcaFrame::kHead, threads);
    if (local) gpca_plain_.emplace(take, cols, mesh, detail::GlobalPcaFrame::kPrincipalAxes, threads);
    if (local) donors_of_ = detail::rank_donors(take, cols, mesh, here, kRankedDonors, threads);
    have_[kNeutral] = true;
    have_[kLocalPca] = pca_.has_value();
    have_[kGlobalPcaHead] = gpca_ && gpca_->ok();
    have_[kGlobalPcaPlain] = gpca_plain_ && gpca_plain_->ok();
    have_[kRigidCarry] = have_[kTemporal] = local;
    have_[kDonorPattern] = have_[kRigidDonors] = donors_of_.has_value();
}

// Marker i at frame f carried from the gap's end samples: `move(e, &q)`
// gives the end sample at frame e moved to f; the two ends are blended
// linearly across the gap (the nearer end counts more).
template <typename Move>
bool EstimatorSet::carry_from_ends(std::size_t f, const Ends& ends, const Move& move, Eigen::Vector3d* out_p) const {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    double wsum = 0.0;
    for (const long e : {ends.e0, ends.e1}) {
        Eigen::Vector3d moved;
        if (e < 0 || !move(static_cast<std::size_t>(e), &moved)) continue;
        const double other = e == ends.e0 ? static_cast<double>(ends.e1) : static_cast<double>(ends.e0);
        const double w = other < 0 ? 1.0 : std::abs(other - static_cast<double>(f));
        sum += w * moved;
        wsum += w;
    }
    if (!(wsum > 0.0)) return false;
    *out_p = sum / wsum;
    return true;
}

// Donor k at positions p (frame f) and captured at frame e.
bool EstimatorSet::usable_at(int k, const double* p, long e) const {
    return detail::finite3(p + 3 * k) && (e < 0 || here_[static_cast<std::size_t>(e) * nm_ + cols_[k]]);
}

// Marker i's sample at frame e moved rigidly by the fit of `donors` from e to p.
bool EstimatorSet::rigid_move(int i, const double* p, std::size_t e, const std::vector<int>& donors,
                              Eigen::Vector3d* q) const {
    Eigen::Matrix3d rot;
    Eigen::Vector3d tr;
    if (!detail::fit_rigid_pairs(
                donors.size(), [&](std::size_t k) { return Eigen::Vector3d(take_.at(e, cols_[donors[k]])); },
                [&](std::size_t k) { return Eigen::Vector3d(Eigen::Map<const Eigen::Vector3d>(p + 3 * donors[k])); },
                &rot, &tr))
        return false;
    *q = rot * take_.at(e, cols_[i]) + tr;
    return true;
}

// The mesh neighbours present at f and at an end carry i's end sample
// rigidly (Horn); with fewer than 3 of the 1-ring, the ring beyond.
bool EstimatorSet::rigid_carry(int i, const double* p, std::size_t f, const Ends& ends, Eigen::Vector3d* out_p) const {
    auto move = [&](std::size_t e, Eigen::Vector3d* q) {
        thread_local std::vector<int> donors_tls;
        std::vector<int>& donors = donors_tls;  // (one lookup of the thread's storage)
        donors.clear();
        const long end = static_cast<long>(e);
        for (int k : mesh_.neighbors(i))
            if (usable_at(k, p, end)) donors.push_back(k);
        if (donors.size() < 3)
            for (int j : mesh_.neighbors(i))
                for (int k : mesh_.neighbors(static_cast<std::size_t>(j)))
                    if (k != i && usable_at(k, p, end) && std::find(donors.begin(), donors.end(), k) == donors.end())
                        donors.push_back(k);
        return rigid_move(i, p, e, donors, q);
    };
    return carry_from_ends(f, ends, move, out_p);
}

// Donors from outside the mesh were checked on captured samples only: a
// filled one would carry its own error on, and it need not be small.
bool EstimatorSet::captured_donor(int k, const double* p, std::size_t f, const Ends& ends) const {
    return here_[f * nm_ + cols_[k]] && usable_at(k, p, ends.e0) && usable_at(k, p, ends.e1);
}

// The markers whose distance to i varies least over the take (wherever
// the mesh puts them: on a body, those of i's segment), captured at f and
// at both ends, carry i's end samples rigidly.
bool EstimatorSet::rigid_donors(int i, const double* p, std::size_t f, const Ends& ends, Eigen::Vector3d* out_p) const {
    thread_local std::vector<int> donors_tls;
    std::vector<int>& donors = donors_tls;  // (one lookup of the thread's storage)
    donors.clear();
    for (int k : donors_of_->by_distance[static_cast<std::size_t>(i)])
        if (donors.size() < kRigidDonorsFitted && captured_donor(k, p, f, ends)) donors.push_back(k);
    if (donors.size() < 3) return false;
    auto move = [&](std::size_t e, Eigen::Vector3d* q) { return rigid_move(i, p, e, donors, q); };
    return carry_from_ends(f, ends, move, out_p);
}

// Vicon's pattern fill with the donor of steadiest offset over the take
// captured at f and at both ends: i moves as the donor does, its offset
// blended from the ends.
bool EstimatorSet::donor_pattern(int i, const double* p, std::size_t f, const Ends& ends,
                                 Eigen::Vector3d* out_p) const {
    const std::vector<int>& ranked = donors_of_->by_offset[static_cast<std::size_t>(i)];
    const auto donor = std::find_if(ranked.begin(), ranked.end(), [&](int k) { return captured_donor(k, p, f, ends); });
    if (donor == ranked.end()) return false;
    const int k = *donor;
    auto move = [&](std::size_t e, Eigen::Vector3d* q) {
        *q = take_.at(e, cols_[i]) - take_.at(e, cols_[k]) + Eigen::Map<const Eigen::Vector3d>(p + 3 * k);
        return true;
    };
    return carry_from_ends(f, ends, move, out_p);
}

// The "spline" method's interpolation between the gap ends, per frame.
bool EstimatorSet::temporal(int i, std::size_t f, const Ends& ends, Eigen::Vector3d* out_p) const {
    if (ends.e0 < 0 || ends.e1 < 0) return false;
    *out_p = interpolate(take_, static_cast<std::size_t>(cols_[i]), static_cast<std::size_t>(ends.e0),
                         static_cast<std::size_t>(ends.e1), f, true, here_.data());
    return true;
}

// Estimator k other than the neutral-reference one for marker i from
// positions p at frame f; `fits`: the neighbourhoods' rotations for the
// local PCA, where the neutral-reference estimate has fitted them.
bool EstimatorSet::from_frame(Estimator k, int i, const double* p, std::size_t f, const Ends& ends,
                              const LocalPredictor::NeighborFits* fits, Eigen::Vector3d* out_p) const {
    switch (k) {
        case kLocalPca: return pca_ && pca_->predict(i, p, out_p, fits) >= options_.min_neighbors;
        case kGlobalPcaHead: return gpca_ && gpca_->predict(i, p, out_p);
        case kGlobalPcaPlain: return gpca_plain_ && gpca_plain_->predict(i, p, out_p);
        case kRigidCarry: return rigid_carry(i, p, f, ends, out_p);
        case kTemporal: return temporal(i, f, ends, out_p);
        case kDonorPattern: return donors_of_ && donor_pattern(i, p, f, ends, out_p);
        case kRigidDonors: return donors_of_ && rigid_donors(i, p, f, ends, out_p);
        case kNeutral:
        case kEstimators: break;
    }
    return false;
}

// The estimate of marker i from positions p: the weighted mean of the
// estimators with a weight that can give one. Where one of them cannot,
// the weights are those of least error among the estimators that can
// (from the gap's calibration), so that losing the best one does not
// leave the others in the proportions they had beside it. With none of
// them, the neutral-reference estimate if it has weight or "local" asked
// for it.
bool EstimatorSet::estimate(int i, const double* p, std::size_t f, const Ends& ends, const Mix& weights,
                            const BlendGap* gap, Eigen::Vector3d* out_p) const {
    Mix w = weights;
    std::array<Eigen::Vector3d, kEstimators> e;
    for (auto& v : e) v.setZero();
    std::array<bool, kEstimators> ok{}, tried{};
    // The local PCA rotates the neighborhoods that the neutral-reference
    // estimate fits: it takes their rotations from it.
    thread_local LocalPredictor::NeighborFits fits_tls;
    LocalPredictor::NeighborFits& fits = fits_tls;  // (one lookup of the thread's storage)
    const bool share = w[kNeutral] > 0.0 && w[kLocalPca] > 0.0 && pca_ && pred_.method() == FrameMethod::kFit;
    // The global PCAs see the frame's captured markers only, as their
    // calibration did: a filled one would pass its error on to the whole set.
    // Made once an estimate, for both.
    thread_local std::vector<double> captured_tls;
    std::vector<double>& captured = captured_tls;  // (one lookup of the thread's storage)
    const double* captured_p = nullptr;
    auto captured_only = [&] {
        if (captured_p) return captured_p;
        captured.assign(p, p + 3 * mm_);
        for (std::size_t q = 0; q < mm_; ++q)
            if (!here_[f * nm_ + cols_[q]])
                for (int c = 0; c < 3; ++c) captured[3 * q + c] = std::nan("");
        return captured_p = captured.data();
    };
    auto compute = [&](int k) {
        tried[k] = true;
        if (k == kGlobalPcaHead || k == kGlobalPcaPlain)
            ok[k] = from_frame(static_cast<Estimator>(k), i, captured_only(), f, ends, nullptr, &e[k]);
        else if (k == kNeutral)
            ok[k] = (share ? pred_.predict(i, p, &e[k], &fits) : pred_.predict(i, p, &e[k])) >= options_.min_neighbors;
        else
            ok[k] = from_frame(static_cast<Estimator>(k), i, p, f, ends, share ? &fits : nullptr, &e[k]);
    };
    bool lost = false;
    for (int k = 0; k < kEstimators; ++k)
        if (w[k] > 0.0) compute(k), lost = lost || !ok[k];
    if (lost && gap) {
        for (int k = 0; k < kEstimators; ++k)
            if (!tried[k] && std::isfinite(gap->moments(k, k))) compute(k);
        Mix again;
        if (combination_weights(gap->moments, ok, eps_, gap->trust, &again)) w = again;
    }
    double total = 0.0;
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    for (int k = 0; k < kEstimators; ++k)
        if (ok[k] && w[k] > 0.0) sum += w[k] * e[k], total += w[k];
    if (total > 0.0) {
        *out_p = sum / total;
        return true;
    }
    // With no estimator able to give one, "local" falls back on the
    // neutral-reference estimate (which had no weight, or it would count).
    if (w[kNeutral] > 0.0 || !local()) return false;
    return pred_.predict(i, p, out_p) >= options_.min_neighbors;
}

// truth - estimate at a captured frame f, with marker i taken out, for
// each estimator k of `want` alone (unit weight), from one gather of the
// frame: what estimate() gives with that estimator only, falling back on
// the neutral-reference estimate (computed once) as it does.
void EstimatorSet::errors_at(std::size_t f, int i, const Ends& ends, const Flags& want, const std::vector<int>& hidden,
                             Errors* d, Flags* ok) const {
    // The thread's buffers, looked up once a call (in a shared library each lookup is a call).
    struct ErrorBuffers {
        std::vector<double> pos, captured;
        LocalPredictor::NeighborFits fits;
    };
    thread_local ErrorBuffers tls;
    ErrorBuffers& buf = tls;
    std::vector<double>& pos = buf.pos;
    detail::gather_frame(take_, cols_, f, pos);
    const Eigen::Vector3d truth = Eigen::Map<const Eigen::Vector3d>(pos.data() + 3 * i);
    for (int c = 0; c < 3; ++c) pos[3 * i + c] = std::nan("");
    // The estimators that see captured markers only (sees_captured_only)
    // see the frame without the hidden ones; the others will have their
    // fills, and see them as captured.
    std::vector<double>& captured = buf.captured;
    if (!hidden.empty()) {
        captured = pos;
        for (const int k : hidden)
            for (int c = 0; c < 3; ++c) captured[3 * k + c] = std::nan("");
    }
    const double* const only_captured = hidden.empty() ? pos.data() : captured.data();
    // The neutral-reference estimate: estimator 0, and the fallback of the others.
    // With the local PCA wanted, computed first: it takes the rotations of
    // the neighborhoods from it (as in estimate()).
    int neutral_state = -1;  // -1: not computed; 0: failed; 1: in neutral
    Eigen::Vector3d neutral;
    LocalPredictor::NeighborFits& fits = buf.fits;
    const bool share = want[1] && pca_ && pred_.method() == FrameMethod::kFit;
    auto fallback = [&](Eigen::Vector3d* p) {
        if (neutral_state < 0)
            neutral_state = (share ? pred_.predict(i, pos.data(), &neutral, &fits)
                                   : pred_.predict(i, pos.data(), &neutral)) >= options_.min_neighbors;
        if (neutral_state) *p = neutral;
        return neutral_state == 1;
    };
    if (share) {
        Eigen::Vector3d unused;
        fallback(&unused);
    }
    for (int k = 0; k < kEstimators; ++k) {
        (*ok)[k] = false;
        if (!want[k]) continue;
        Eigen::Vector3d p;
        const double* seen = sees_captured_only(k) ? only_captured : pos.data();
        bool got = k == kNeutral ? fallback(&p)
                                 : from_frame(static_cast<Estimator>(k), i, seen, f, ends, share ? &fits : nullptr, &p);
        if (!got && k != kNeutral && local()) got = fallback(&p);
        if (got) (*d)[k] = truth - p, (*ok)[k] = true;
    }
}

// A gap's calibration: the weights of "local" from gaps of its length
// simulated in the captured runs beside it, and for the blending methods
// the local deformation at its ends.
class GapCalibration {
public:
    GapCalibration(const EstimatorSet& est, const Take& take, const std::vector<std::uint8_t>& here,
                   const std::vector<int>& cols, const GapFillOptions& options, bool blend)
        : est_(est),
          here_(here),
          cols_(cols),
          nm_(take.num_markers()),
          nf_(take.num_frames()),
          blend_(blend),
          window_(std::max<std::size_t>(1,
                                        static_cast<std::size_t>(std::lround(options.blend_window_s * take.rate())))),
          max_sim_(static_cast<std::size_t>(std::lround(kLongestSimulatedGapS * take.rate()))) {}

    // Gap g of mesh marker i, calibrated.
    BlendGap calibrate(const Gap& g, int i) const;

private:
    // One gap's errors at the frames of its windows, by frame: the windows
    // of its simulated gaps and of its real ends share frames. Estimators
    // not anchored at the gap's ends do not depend on them, and each is
    // computed on its own (errors_at), so an entry computed for `all`
    // serves any subset of them.
    struct WindowCache {
        Flags all;  // what each entry holds: the gap's estimators not anchored()
        // The other markers the real gap lacks throughout (co_missing), taken
        // out of every frame it is calibrated on for the estimators that see
        // captured markers only: judged as they will fill it, without them.
        std::vector<int> hidden;
        std::vector<std::size_t> frames;
        std::vector<Errors> errors;
        std::vector<Flags> ok;
    };
    std::vector<std::size_t> run_from(std::size_t start, int step, int i, std::size_t count) const;
    void window_errors(const std::vector<std::size_t>& run, int i, const Ends& ends, const Flags& want,
                       WindowCache* cache, Errors* sum, Counts* count) const;
    bool end_deformation(const std::vector<std::size_t>& run, int i, const Ends& ends, const Mix& w, WindowCache* cache,
                         Eigen::Vector3d* d) const;
    std::array<SideMoments, 2> simulated_errors(int i, std::size_t first, std::size_t end, WindowCache* cache) const;
    std::vector<int> co_missing(int i, std::size_t first, std::size_t end) const;

    const EstimatorSet& est_;
    const std::vector<std::uint8_t>& here_;
    const std::vector<int>& cols_;  // the take's column of each mesh marker
    const std::size_t nm_, nf_;
    const bool blend_;
    const std::size_t window_;   // the frames an end deformation is measured over
    const std::size_t max_sim_;  // the longest simulated gap, in frames
};

// Captured frames of mesh marker i next to a gap end, walking away from it.
std::vector<std::size_t> GapCalibration::run_from(std::size_t start, int step, int i, std::size_t count) const {
    std::vector<std::size_t> fr;
    for (std::size_t k = 0; k < count; ++k) {
        const long f = static_cast<long>(start) + step * static_cast<long>(k);
        if (f < 0 || f >= static_cast<long>(nf_) || !here_[static_cast<std::size_t>(f) * nm_ + cols_[i]]) break;
        fr.push_back(static_cast<std::size_t>(f));
    }
    return fr;
}

// Per estimator k of `want` (not anchored(), within cache->all), the sum and
// count of its errors over the first `window_` frames of `run`, in run order.
void GapCalibration::window_errors(const std::vector<std::size_t>& run, int i, const Ends& ends, const Flags& want,
                                   WindowCache* cache, Errors* sum, Counts* count) const {
    for (Eigen::Vector3d& v : *sum) v.setZero();
    count->fill(0);
    for (std::size_t q = 0; q < run.size() && q < window_; ++q) {
        const auto at = std::find(cache->frames.begin(), cache->frames.end(), run[q]);
        std::size_t e = static_cast<std::size_t>(at - cache->frames.begin());
        if (at == cache->frames.end()) {
            cache->frames.push_back(run[q]);
            cache->errors.emplace_back();
            cache->ok.emplace_back();
            est_.errors_at(run[q], i, ends, cache->all, cache->hidden, &cache->errors.back(), &cache->ok.back());
        }
        const Errors& one = cache->errors[e];
        const Flags& ok = cache->ok[e];
        for (int k = 0; k < kEstimators; ++k)
            if (!anchored(k) && want[k] && ok[k]) (*sum)[k] += one[k], ++(*count)[k];
    }
}

// The local deformation at a gap end: per estimator, the mean of
// truth - estimate over the first `window_` frames of the run next to the
// end, combined with the weights. The rigid carry and the temporal
// interpolation are anchored at the end sample (d = 0 there); measured
// beyond it they would only show their extrapolation error.
bool GapCalibration::end_deformation(const std::vector<std::size_t>& run, int i, const Ends& ends, const Mix& w,
                                     WindowCache* cache, Eigen::Vector3d* d) const {
    Flags want;
    for (int k = 0; k < kEstimators; ++k) want[k] = !anchored(k) && w[k] > 0.0;
    Errors sum;
    Counts n;
    window_errors(run, i, ends, want, cache, &sum, &n);
    Eigen::Vector3d total = Eigen::Vector3d::Zero();
    double wsum = 0.0;
    for (int k = 0; k < kEstimators; ++k) {
        if (!(w[k] > 0.0)) continue;
        if (anchored(k)) {
            wsum += w[k];
            continue;
        }
        if (n[k] == 0) continue;
        total += w[k] * sum[k] / static_cast<double>(n[k]);
        wsum += w[k];
    }
    if (!(wsum > 0.0)) return false;
    *d = total / wsum;
    return true;
}

// Calibration: a gap of the real one's length (at most kLongestSimulatedGapS) simulated in
// the captured run just before it, and one just after, filled the way
// the real one will be (estimate + blended end deformation); per side,
// the sums of the products of the errors of the estimators available,
// each alone (SideMoments). The estimators are judged on the same
// frames, each frame gathered once for all of them.
std::array<SideMoments, 2> GapCalibration::simulated_errors(int i, std::size_t first, std::size_t end,
                                                            WindowCache* cache) const {
    std::array<SideMoments, 2> sides;
    Errors res;
    const std::size_t len = std::min(end - first, max_sim_);
    for (int side = 0; side < 2; ++side) {
        // The captured run next to the real gap: [lo, hi] inclusive.
        std::vector<std::size_t> run =
                side == 0 ? (first > 0 ? run_from(first - 1, -1, i, len + 2 * window_ + 2) : std::vector<std::size_t>{})
                          : (end < nf_ ? run_from(end, +1, i, len + 2 * window_ + 2) : std::vector<std::size_t>{});
        if (run.size() < 2 * window_ + 3) continue;
        std::sort(run.begin(), run.end());
        const std::size_t sim_len = std::min(len, run.size() - 2 * window_);
        const std::size_t s0 = run[0] + window_, s1 = s0 + sim_len;  // simulated [s0, s1)
        Ends ends;
        ends.e0 = static_cast<long>(s0) - 1;
        ends.e1 = static_cast<long>(s1);
        std::vector<std::size_t> before, after;
        for (long f = ends.e0; f >= static_cast<long>(run[0]); --f) before.push_back(static_cast<std::size_t>(f));
        for (std::size_t f = s1; f <= run.back(); ++f) after.push_back(f);
        // end_deformation with estimator k alone: the mean error over the
        // first `window_` frames of the run (not anchored()), or 0 for the
        // estimators anchored at the end sample; use[k] false where none
        // of those frames gives one, which skips this side for k.
        Errors d0, d1, one;
        for (Errors* e : {&d0, &d1, &one})
            for (Eigen::Vector3d& v : *e) v.setZero();
        Flags use = est_.available(), ok;
        auto end_of = [&](const std::vector<std::size_t>& frames, Errors* d) {
            Errors sum;
            Counts cnt;
            Flags need;
            for (int k = 0; k < kEstimators; ++k) need[k] = use[k] && !anchored(k);
            window_errors(frames, i, ends, need, cache, &sum, &cnt);
            for (int k = 0; k < kEstimators; ++k) {
                if (!use[k]) continue;
                if (anchored(k))
                    (*d)[k].setZero();
                else if (cnt[k] == 0)
                    use[k] = false;
                else
                    (*d)[k] = sum[k] / static_cast<double>(cnt[k]);
            }
        };
        end_of(before, &d0);
        end_of(after, &d1);
        const std::size_t step = std::max<std::size_t>(1, sim_len / 30);
        for (std::size_t f = s0; f < s1; f += step) {
            est_.errors_at(f, i, ends, use, cache->hidden, &one, &ok);
            const double t = static_cast<double>(f - s0 + 1) / static_cast<double>(sim_len + 1);
            for (int k = 0; k < kEstimators; ++k)
                if (ok[k]) res[k] = one[k] - ((1.0 - t) * d0[k] + t * d1[k]);
            for (int k = 0; k < kEstimators; ++k)
                for (int l = 0; l <= k && ok[k]; ++l)
                    if (ok[l]) sides[side].add(k, l, res[k].dot(res[l]));
        }
    }
    return sides;
}

// The mesh markers other than i missing throughout [first, end) (cut by the
// same occlusion): the estimators that see captured markers only fill
// the gap without them. Those missing for part of it are there for the
// rest, and the other estimators take their fills.
std::vector<int> GapCalibration::co_missing(int i, std::size_t first, std::size_t end) const {
    std::vector<int> out;
    for (std::size_t k = 0; k < cols_.size(); ++k) {
        bool throughout = static_cast<int>(k) != i;
        for (std::size_t f = first; f < end && throughout; ++f) throughout = !here_[f * nm_ + cols_[k]];
        if (throughout) out.push_back(static_cast<int>(k));
    }
    return out;
}

BlendGap GapCalibration::calibrate(const Gap& g, int i) const {
    BlendGap b;
    b.first = g.first;
    b.end = g.first + g.length;
    b.e0 = g.first > 0 ? static_cast<long>(g.first) - 1 : -1;
    b.e1 = b.end < nf_ ? static_cast<long>(b.end) : -1;
    b.weight = est_.method_weight();
    // What the windows can ask for: every estimator for "local" (its
    // weights come from them), the method's one otherwise.
    WindowCache cache;
    for (int k = 0; k < kEstimators; ++k)
        cache.all[k] = !anchored(k) && (est_.local() ? est_.available()[k] : b.weight[k] > 0.0);
    if (est_.local()) {
        cache.hidden = co_missing(i, b.first, b.end);
        // The combination of least mean squared error on the simulated
        // gaps; an estimator that cannot be checked there gets no weight.
        Mix w{};
        const std::array<SideMoments, 2> sides = simulated_errors(i, b.first, b.end, &cache);
        const bool longer = b.end - b.first > max_sim_;
        if (cross_validated_weights(sides, est_.available(), est_.eps(), longer, &w, &b.moments, &b.trust))
            b.weight = w;
        b.predicted_rms = std::sqrt(combination_error(b.moments, b.weight));
        if (longer) b.longer_by = static_cast<double>(b.end - b.first) / static_cast<double>(max_sim_);
    }
    if (blend_) {
        const Ends ends{b.e0, b.e1};
        const bool has0 = b.e0 >= 0 && end_deformation(run_from(static_cast<std::size_t>(b.e0), -1, i, window_), i,
                                                       ends, b.weight, &cache, &b.carry.d0);
        const bool has1 = b.e1 >= 0 && end_deformation(run_from(static_cast<std::size_t>(b.e1), +1, i, window_), i,
                                                       ends, b.weight, &cache, &b.carry.d1);
        b.carry.f0 = has0 ? b.e0 : -1;
        b.carry.f1 = has1 ? b.e1 : -1;
    }
    return b;
}

// Per mesh marker, its calibrated gaps in frame order. Each gap's
// calibration is independent of the others': in parallel, gathered in gap order.
std::vector<std::vector<BlendGap>> calibrate_gaps(const GapCalibration& calibration, const std::vector<Gap>& gaps,
                                                  const std::vector<int>& mesh_of, std::size_t mesh_markers,
                                                  int threads) {
    std::vector<std::optional<BlendGap>> per_gap(gaps.size());
#pragma omp parallel for schedule(dynamic) num_threads(threads)
    for (std::size_t gi = 0; gi < gaps.size(); ++gi) {
        const int i = mesh_of[gaps[gi].marker];
        if (i >= 0) per_gap[gi] = calibration.calibrate(gaps[gi], i);
    }
    std::vector<std::vector<BlendGap>> blend_of(mesh_markers);
    for (std::size_t gi = 0; gi < gaps.size(); ++gi)
        if (per_gap[gi]) blend_of[static_cast<std::size_t>(mesh_of[gaps[gi].marker])].push_back(*per_gap[gi]);
    return blend_of;
}

// The calibrated gap of `gaps` (one marker's, in frame order) that holds frame f, if any.
const BlendGap* gap_holding(const std::vector<BlendGap>& gaps, std::size_t f) {
    const auto it = std::upper_bound(gaps.begin(), gaps.end(), f,
                                     [](std::size_t frame, const BlendGap& g) { return frame < g.end; });
    return it != gaps.end() && it->first <= f ? &*it : nullptr;
}

// The candidate (mesh markers missing at a frame) with the most present
// neighbours in `pos`; ties go to the first name, not the first column: the
// fill must not depend on marker order. Its index in `candidates`, and
// the count in *count.
std::size_t best_supported(const std::vector<int>& candidates, const LocalPredictor& pred, const MarkerMesh& mesh,
                           const double* pos, int* count) {
    std::size_t best = 0;
    int best_count = -1;
    for (std::size_t k = 0; k < candidates.size(); ++k) {
        const int c = pred.present_neighbors(candidates[k], pos);
        if (c > best_count || (c == best_count && mesh.names()[static_cast<std::size_t>(candidates[k])] <
                                                          mesh.names()[static_cast<std::size_t>(candidates[best])]))
            best_count = c, best = k;
    }
    *count = best_count;
    return best;
}

// Eq. 3 greedy per frame: the missing mesh markers, most present neighbours
// first, each estimated with its gap's weights and blended end
// deformation; filled markers serve as neighbours for the rest. Frames are
// filled independently of each other: in parallel. Per take column, the
// samples filled with fewer than min_neighbors captured neighbors (from
// neighbors that were filled themselves), counted per thread and summed.
void fill_frames(const EstimatorSet& est, const Take& take, Take& out, const std::vector<std::uint8_t>& here,
                 const MarkerMesh& mesh, const std::vector<int>& cols, const std::vector<std::uint8_t>& blocked,
                 const std::vector<std::vector<BlendGap>>& blend_of, const GapFillOptions& options, int threads,
                 ProgressTicker& ticker, std::vector<std::size_t>& from_fills) {
    const std::size_t nm = take.num_markers(), nf = take.num_frames(), mm = cols.size();
    std::atomic<std::size_t> done{0};
    from_fills.assign(nm, 0);
#pragma omp parallel num_threads(threads)
    {
        std::vector<std::size_t> chained(nm, 0);
        std::vector<double> pos;  // the frame at hand, in mesh order
        std::vector<int> candidates;
#pragma omp for schedule(static)
        for (std::size_t f = 0; f < nf; ++f) {
            if (omp_get_thread_num() == 0) ticker.tick(done.load());
            ++done;
            candidates.clear();
            detail::gather_frame(take, cols, f, pos);
            for (std::size_t i = 0; i < mm; ++i)
                if (!detail::finite3(pos.data() + 3 * i) && !blocked[f * nm + cols[i]])
                    candidates.push_back(static_cast<int>(i));
            while (!candidates.empty()) {
                int best_count = 0;
                const std::size_t best = best_supported(candidates, est.predictor(), mesh, pos.data(), &best_count);
                // With too few neighbors, "local" still has the estimators that
                // do not need them (the global PCAs, the temporal interpolation),
                // as its calibration weighted them; the other methods stop here.
                if (best_count < options.min_neighbors && !est.local()) break;
                const int i = candidates[best];
                candidates.erase(candidates.begin() + static_cast<std::ptrdiff_t>(best));
                const BlendGap* gap = gap_holding(blend_of[static_cast<std::size_t>(i)], f);
                Eigen::Vector3d p;
                const Ends ends = gap ? Ends{gap->e0, gap->e1} : Ends{};
                if (!est.estimate(i, pos.data(), f, ends, gap ? gap->weight : only(kNeutral), gap, &p)) continue;
                if (gap) p += gap->carry.at(f);
                for (int c = 0; c < 3; ++c) pos[3 * i + c] = p(c);
                out.at(f, cols[i]) = p;
                out.flags()[f * nm + cols[i]] = kFilled;
                int captured = 0;
                for (int k : mesh.neighbors(static_cast<std::size_t>(i))) captured += here[f * nm + cols[k]];
                if (captured < options.min_neighbors) ++chained[cols[i]];
            }
        }
#pragma omp critical
        for (std::size_t m = 0; m < nm; ++m) from_fills[m] += chained[m];
    }
}

// The neighbor-based methods (is_neighbor_based): each gap calibrated
// (GapCalibration), then every frame filled from its neighbors
// (fill_frames). `take` and `out` may be the same take, filled in place:
// `here` (#F x #M) says which samples were captured, and the fill reads
// `take` only there, or at the frame it fills. The calibrated gaps, per
// mesh marker in frame order, for the report.
std::vector<std::vector<BlendGap>> fill_from_neighbors(const Take& take, Take& out,
                                                       const std::vector<std::uint8_t>& here, const MarkerMesh& mesh,
                                                       const std::vector<int>& cols, const std::vector<Gap>& gaps,
                                                       const std::vector<std::uint8_t>& blocked,
                                                       const GapFillOptions& options, FillMethod method,
                                                       ProgressTicker& ticker, std::vector<std::size_t>& from_fills) {
    const int threads = options.threads > 0 ? options.threads : omp_get_max_threads();
    const EstimatorSet est(take, here, mesh, cols, options, method, threads);
    const bool blend = method == FillMethod::kLocal || method == FillMethod::kLocalNeutral;
    const GapCalibration calibration(est, take, here, cols, options, blend);
    std::vector<int> mesh_of(take.num_markers(), -1);
    for (std::size_t i = 0; i < cols.size(); ++i) mesh_of[cols[i]] = static_cast<int>(i);
    const std::vector<std::vector<BlendGap>> blend_of =
            calibrate_gaps(calibration, gaps, mesh_of, cols.size(), threads);
    fill_frames(est, take, out, here, mesh, cols, blocked, blend_of, options, threads, ticker, from_fills);
    return blend_of;
}

// The options' method, once the options and (where `coordinates`) the take are checked.
FillMethod check_fill(const Take& take, const GapFillOptions& options, bool coordinates = true) {
    const FillMethod method = parse_fill_method(options.method);
    if (options.min_neighbors < 1) throw std::invalid_argument("min_neighbors must be at least 1");
    const std::pair<const char*, double> non_negative[] = {{"max_gap_frames", options.max_gap_frames},
                                                           {"max_gap_s", options.max_gap_s},
                                                           {"max_edge_gap_s", options.max_edge_gap_s},
                                                           {"blend_window_s", options.blend_window_s}};
    for (const auto& [name, value] : non_negative)
        if (!(value >= 0.0))
            throw std::invalid_argument(std::string(name) + " must be >= 0 (0: no limit), not " +
                                        std::to_string(value));
    if (coordinates) check_coordinates(take, "fill_gaps");
    return method;
}

// take.present(f, m) at [f * #M + m], frames in parallel.
std::vector<std::uint8_t> present_mask(const Take& take, int threads) {
    const std::size_t nm = take.num_markers(), nf = take.num_frames();
    std::vector<std::uint8_t> mask(nf * nm);
#pragma omp parallel for schedule(static) num_threads(threads)
    for (std::size_t f = 0; f < nf; ++f)
        for (std::size_t m = 0; m < nm; ++m) mask[f * nm + m] = take.present(f, m);
    return mask;
}

// FilledGap's expected error is the predicted RMS error (BlendGap::
// predicted_rms) x kExpectedPerPredicted, x longer_by^kLongerGapExponent for
// a gap longer than the simulated ones (whose error grows beyond what they
// show); its 90% bound is that x kBound90PerExpected. Measured by
// `tools/calibrate_fill_confidence.py` (seeds 101-110, disjoint from
// docs/evaluation.md's 1-3) on random gaps in the four AnimFace takes:
// on the 3557 gaps of 0.1-5 s, actual / predicted has median 1.21 and 90%
// quantile 2.86 (Spearman 0.81); on 868 gaps of 5-12 s (`--long`) the
// median of actual / (1.21 predicted) grows from 1.05 (5-6 s) to 1.45
// (10-12 s), about as longer_by^0.53 (least squares in logs); with the
// exponent 0.5 its median is 1.02 and 89.7% of them fall under the bound.
// The ratio does not narrow with the gap's length (its 90% quantile / median
// is 1.8-2.6 in every length bin), so one factor serves all.
constexpr double kExpectedPerPredicted = 1.21;
constexpr double kLongerGapExponent = 0.5;
constexpr double kBound90PerExpected = 2.37;

// The report of gap g of `marker`, which was (partly) filled by `method`:
// with the calibration `b` of "local", its estimators' weights and the
// error they predict; without (the other methods), NaN and the method alone.
FilledGap filled_gap(const std::string& marker, const Gap& g, const BlendGap* b, const std::string& method) {
    constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
    FilledGap out{marker, g.first, g.length, kNaN, kNaN, {method}, {1.0}};
    if (!b) return out;
    out.estimators.clear();
    out.weights.clear();
    for (int k = 0; k < kEstimators; ++k)
        if (b->weight[k] > 0.0) out.estimators.emplace_back(kEstimatorNames[k]), out.weights.push_back(b->weight[k]);
    out.expected_error = kExpectedPerPredicted * std::pow(b->longer_by, kLongerGapExponent) * b->predicted_rms;
    out.error_bound90 = kBound90PerExpected * out.expected_error;
    return out;
}

// GapFillReport::gaps: each gap of `gaps` (found on `here`, in marker then
// frame order) with a sample present in `after`; `blend_of` holds the
// calibrated gaps of "local" per mesh marker (mesh_of: a take column's),
// empty for the other methods.
std::vector<FilledGap> filled_gaps(const Take& take, const std::vector<Gap>& gaps,
                                   const std::vector<std::uint8_t>& after,
                                   const std::vector<std::vector<BlendGap>>& blend_of, const std::vector<int>& mesh_of,
                                   const std::string& method) {
    const std::size_t nm = take.num_markers();
    std::vector<FilledGap> out;
    for (const Gap& g : gaps) {
        bool filled = false;
        for (std::size_t f = g.first; f < g.first + g.length && !filled; ++f) filled = after[f * nm + g.marker] != 0;
        if (!filled) continue;
        const int i = mesh_of[g.marker];
        const BlendGap* b =
                i >= 0 && !blend_of.empty() ? gap_holding(blend_of[static_cast<std::size_t>(i)], g.first) : nullptr;
        out.push_back(filled_gap(take.names()[g.marker], g, b, method));
    }
    return out;
}

// Fills `take` into `out`, a copy of it, or `take` itself when `out` is
// `take` (is_neighbor_based methods only).
void fill_into(const Take& take, Take& out, const MarkerMesh* mesh_in, const GapFillOptions& options, FillMethod method,
               const ProgressFn& progress, GapFillReport& report) {
    ProgressTicker ticker(progress, "fill", take.num_frames());
    report.method = to_string(method);
    report.units = take.units();
    const std::size_t nm = take.num_markers(), nf = take.num_frames();
    const int threads = options.threads > 0 ? options.threads : omp_get_max_threads();
    // Which samples were captured: `take` may be `out`, filled as it goes.
    const std::vector<std::uint8_t> here = present_mask(take, threads);
    const std::vector<Gap> gaps = detail::find_gaps(here.data(), nf, nm);
    const std::size_t limit = gap_limit(take, options), edge_limit = edge_gap_limit(take, options);
    std::vector<bool> blocked_gap(gaps.size(), false);
    std::vector<std::uint8_t> blocked(nf * nm, 0);
    for (std::size_t g = 0; g < gaps.size(); ++g)
        if ((limit > 0 && gaps[g].length > limit) || too_long_at_edge(gaps[g], edge_limit)) {
            blocked_gap[g] = true;
            for (std::size_t f = gaps[g].first; f < gaps[g].first + gaps[g].length; ++f)
                blocked[f * nm + gaps[g].marker] = 1;
        }
    std::vector<int> mesh_of(nm, -1);             // the mesh marker of each take column
    std::vector<std::vector<BlendGap>> blend_of;  // the neighbor-based methods' gaps, per mesh marker
    const bool temporal = method == FillMethod::kLinear || method == FillMethod::kSpline;
    if (temporal) {
        fill_temporal(take, out, gaps, method == FillMethod::kSpline, blocked_gap);
    } else if (!gaps.empty()) {
        std::optional<MarkerMesh> own;
        if (!mesh_in) own = MarkerMesh::from_take(take);
        const MarkerMesh& mesh = mesh_in ? *mesh_in : *own;
        const std::vector<int> cols = mesh_to_take_columns(mesh, take);
        for (std::size_t i = 0; i < cols.size(); ++i) mesh_of[cols[i]] = static_cast<int>(i);
        if (method == FillMethod::kPattern)
            detail::fill_pattern(take, out, cols, gaps, blocked_gap);
        else if (method == FillMethod::kRigid)
            detail::fill_rigid(take, out, mesh, cols, gaps, blocked_gap);
        else if (method == FillMethod::kGloersen2016)
            detail::fill_gloersen(take, out, mesh, cols, blocked);
        else
            blend_of = fill_from_neighbors(take, out, here, mesh, cols, gaps, blocked, options, method, ticker,
                                           report.from_fills_per_marker);
    }
    // Report what was filled and what is left, with reasons.
    report.filled_per_marker.assign(nm, 0);
    report.from_fills_per_marker.resize(nm, 0);
    for (std::size_t n : report.from_fills_per_marker) report.from_fills += n;
    const std::vector<std::uint8_t> after = present_mask(out, threads);
    for (std::size_t f = 0; f < nf; ++f)
        for (std::size_t m = 0; m < nm; ++m)
            if (!here[f * nm + m] && after[f * nm + m]) ++report.filled_per_marker[m], ++report.filled;
    if (method != FillMethod::kLocal) blend_of.clear();  // only "local" calibrates its gaps
    report.gaps = filled_gaps(take, gaps, after, blend_of, mesh_of, report.method);
    for (const Gap& g : detail::find_gaps(after.data(), nf, nm)) {
        const std::size_t m = g.marker;
        UnfilledGap u;
        u.marker = take.names()[m];
        u.first = g.first;
        u.length = g.length;
        if (blocked[g.first * nm + m] && too_long_at_edge(g, edge_limit))
            u.reason = "an edge gap (before the marker's first sample or after its last) longer than max_edge_gap_s (" +
                       std::to_string(edge_limit) + " frames)";
        else if (blocked[g.first * nm + m])
            u.reason = "longer than max_gap (" + std::to_string(limit) + " frames)";
        else if (temporal)
            u.reason = "touches the start or end of the take (no sample on one side)";
        else if (mesh_of[m] < 0)
            u.reason = "marker is not in the marker mesh";
        else
            u.reason = "no usable neighbors (fewer than " + std::to_string(options.min_neighbors) + " present)";
        report.still_missing += g.length;
        report.unfilled.push_back(u);
    }
}

// The fill into a copy of `take` (checked by the caller).
GapFillResult fill_copy(const Take& take, const MarkerMesh* mesh, const GapFillOptions& options, FillMethod method,
                        const ProgressFn& progress) {
    GapFillResult result{take, {}};
    fill_into(take, result.take, mesh, options, method, progress, result.report);
    return result;
}

}  // namespace

const std::vector<std::string>& fill_method_names() { return detail::enum_names_of<kFillMethodNames>(); }

FillMethod parse_fill_method(const std::string& name) {
    return detail::parse_enum(kFillMethodNames, name, "gap-fill method");
}

std::string to_string(FillMethod method) { return detail::enum_name(kFillMethodNames, method); }

GapFillResult fill_gaps(const Take& take, const MarkerMesh* mesh, const GapFillOptions& options,
                        const ProgressFn& progress) {
    return fill_copy(take, mesh, options, check_fill(take, options), progress);
}

namespace {

GapFillResult fill_moved(Take&& take, const MarkerMesh* mesh, const GapFillOptions& options, FillMethod method,
                         const ProgressFn& progress) {
    if (!is_neighbor_based(method)) return fill_copy(take, mesh, options, method, progress);
    GapFillResult result{std::move(take), {}};
    fill_into(result.take, result.take, mesh, options, method, progress, result.report);
    return result;
}

}  // namespace

GapFillResult fill_gaps(Take&& take, const MarkerMesh* mesh, const GapFillOptions& options,
                        const ProgressFn& progress) {
    const FillMethod method = check_fill(take, options);
    return fill_moved(std::move(take), mesh, options, method, progress);
}

GapFillResult detail::fill_gaps_unchecked(Take&& take, const MarkerMesh* mesh, const GapFillOptions& options,
                                          const ProgressFn& progress) {
    const FillMethod method = check_fill(take, options, false);
    return fill_moved(std::move(take), mesh, options, method, progress);
}

}  // namespace facecap_pcl
