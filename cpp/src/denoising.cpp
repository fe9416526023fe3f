// SPDX-License-Identifier: MIT
// facecap_pcl: local-coordinate denoising.
#include "facecap_pcl/denoising.h"

#include <omp.h>

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <memory>
#include <optional>
#include <stdexcept>

#include "detail/butterworth.h"
#include "detail/denoising.h"
#include "detail/enum_names.h"
#include "detail/frame_batch.h"
#include "detail/frame_gather.h"
#include "detail/rotations.h"
#include "facecap_pcl/local_coords.h"

namespace facecap_pcl {
namespace {

using detail::Biquad;
using detail::butterworth_sections;
using detail::check_butterworth;
using detail::filtfilt_runs;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Four doubles side by side (GCC's vector extension: AVX2 where the clone
// for it runs, two SSE2 registers otherwise), their masks and lane indices.
typedef double D4 __attribute__((vector_size(32)));
typedef long long I4 __attribute__((vector_size(32)));

[[gnu::always_inline]] inline D4 load4(const double* p) {
    D4 v;
    __builtin_memcpy(&v, p, sizeof v);
    return v;
}
[[gnu::always_inline]] inline void store4(double* p, D4 v) { __builtin_memcpy(p, &v, sizeof v); }

// The spike test's windowed medians of one marker's d: per frame f where
// dc[3 f] is finite (dc: 3 axes per frame, NaN where missing), per axis the
// median of the present values of frames [f - w, f + w] other than f's own
// (the mean of the middle two for an even count), into med[3 f, + 3), and
// the 3-D distance of the sample from it into r[f]; r[f] stays NaN where
// the sample is missing or fewer than two values are left beside it.
// Per axis, the window's present values are kept sorted and slid along f,
// padded with +inf to whole vectors: the counts that find where a value
// leaves or enters, and the moves that make room or close the gap, take
// the same vector operations whatever the values are (they are noise, and
// branches on them would be mispredicted).
__attribute__((target_clones("avx2", "default"))) void window_medians(const double* dc, std::size_t nf, int w,
                                                                      double* r, double* med) {
    constexpr double kInf = std::numeric_limits<double>::infinity();
    // Room for the 2w + 1 values of a window and one +inf at least, in whole
    // vectors; one vector of padding before (read, never chosen, by the
    // insertion) and after (read by the removal).
    const std::size_t vecs = (2 * static_cast<std::size_t>(w) + 2 + 3) / 4, cap = 4 * vecs;
    std::array<std::vector<double>, 3> buf;
    for (std::vector<double>& b : buf) b.assign(cap + 8, kInf);
    std::size_t held = 0;
    auto here = [&](std::ptrdiff_t g) {
        return g >= 0 && g < static_cast<std::ptrdiff_t>(nf) && std::isfinite(dc[3 * static_cast<std::size_t>(g)]);
    };
    const I4 lane{0, 1, 2, 3};
    // The count of the window's values below x (the +inf padding never is).
    auto below = [&](const double* v, double x) {
        I4 n{0, 0, 0, 0};
        for (std::size_t k = 0; k < vecs; ++k) n -= (load4(v + 4 * k) < x);
        return static_cast<std::size_t>(n[0] + n[1] + n[2] + n[3]);
    };
    // The window moves on: the value of frame g_out leaves it, that of g_in
    // enters (each where present); returns, per axis, the rank of frame
    // g_self's value in the new window.
    auto advance = [&](std::ptrdiff_t g_out, std::ptrdiff_t g_in, std::ptrdiff_t g_self, std::size_t(&self_rank)[3]) {
        const bool out = here(g_out), in = here(g_in), judged = here(g_self);
        for (std::size_t c = 0; c < 3; ++c) {
            double* const v = buf[c].data() + 4;
            const double xo = out ? dc[3 * static_cast<std::size_t>(g_out) + c] : 0.0;
            const double xi = in ? dc[3 * static_cast<std::size_t>(g_in) + c] : 0.0;
            const double xs = judged ? dc[3 * static_cast<std::size_t>(g_self) + c] : 0.0;
            // A count of the values below is additive: one count over the
            // old window gives all three ranks.
            std::size_t bi = below(v, xi), bs = below(v, xs);
            if (out) {
                const long long bo = static_cast<long long>(below(v, xo));
                // Close the gap at bo: every entry from it on takes its successor's value.
                for (std::size_t k = 0; k < vecs; ++k) {
                    const D4 now = load4(v + 4 * k), next = load4(v + 4 * k + 1);
                    store4(v + 4 * k, (lane + static_cast<long long>(4 * k)) >= bo ? next : now);
                }
                bi -= xo < xi;
                bs -= xo < xs;
            }
            if (in) {
                // Make room at bi, from the last vector down.
                const long long at = static_cast<long long>(bi);
                for (std::size_t k = vecs; k-- > 0;) {
                    const D4 now = load4(v + 4 * k), prev = load4(v + 4 * k - 1);
                    const I4 idx = lane + static_cast<long long>(4 * k);
                    const D4 xv{xi, xi, xi, xi};
                    store4(v + 4 * k, idx < at ? now : (idx == at ? xv : prev));
                }
                bs += xi < xs;
            }
            self_rank[c] = bs;
        }
        held = held - out + in;
    };
    std::size_t self_rank[3];
    for (std::ptrdiff_t g = 0; g < w; ++g) advance(-1, g, -1, self_rank);
    for (std::size_t f = 0; f < nf; ++f) {
        const std::ptrdiff_t sf = static_cast<std::ptrdiff_t>(f);
        advance(sf - w - 1, sf + w, sf, self_rank);
        r[f] = kNaN;
        if (!here(sf)) continue;
        // The window without the sample: fewer than two values leave it unjudged.
        const std::size_t n = held - 1;
        if (n < 2) continue;
        double dev2 = 0.0;
        for (std::size_t c = 0; c < 3; ++c) {
            const double* const v = buf[c].data() + 4;
            const double x = dc[3 * f + c];
            const std::size_t self = self_rank[c];
            auto pick = [&](std::size_t q) { return v[q < self ? q : q + 1]; };
            // The true median (the mean of the middle two for an even count):
            // it changes sign with the axis, which a plain pick would not.
            const std::size_t half = n / 2;
            double m = pick(half);
            if (n % 2 == 0) m = 0.5 * (m + pick(half - 1));
            med[3 * f + c] = m;
            dev2 += (x - m) * (x - m);
        }
        r[f] = std::sqrt(dev2);
    }
}

// The upper median of the 3-D second differences in `jitter` (0 for none),
// the noise estimators' statistic; reorders `jitter`.
double upper_median(std::vector<float>& jitter) {
    if (jitter.empty()) return 0.0;
    std::nth_element(jitter.begin(), jitter.begin() + static_cast<std::ptrdiff_t>(jitter.size() / 2), jitter.end());
    return static_cast<double>(jitter[jitter.size() / 2]);
}

// The noise level of the take's captured samples (not filled ones) of the
// take columns `cols`: the median 3-D second difference, from at most about
// kNoiseSamples triples of frames spread over the take. A rigid motion of
// the whole take leaves it as it is.
double measure_noise_level(const Take& take, const std::vector<int>& cols) {
    constexpr std::size_t kNoiseSamples = 2000000;
    const std::size_t nf = take.num_frames(), nm = take.num_markers();
    if (nf < 3 || cols.empty()) return 0.0;
    const std::size_t stride = std::max<std::size_t>(1, (nf - 2) * cols.size() / kNoiseSamples);
    auto captured = [&](std::size_t f, std::size_t m) {
        return take.present(f, m) && !(take.flags()[f * nm + m] & kFilled);
    };
    std::vector<float> jitter;
    for (std::size_t f = 1; f + 1 < nf; f += stride)
        for (const int c : cols) {
            const std::size_t m = static_cast<std::size_t>(c);
            if (!captured(f - 1, m) || !captured(f, m) || !captured(f + 1, m)) continue;
            jitter.push_back(static_cast<float>((take.at(f - 1, m) - 2.0 * take.at(f, m) + take.at(f + 1, m)).norm()));
        }
    return upper_median(jitter);
}

// The per-axis median of d (dc: 3 axes per frame, NaN where missing) over
// the up to `count` frames next to `from` on the side `step` (from included)
// that have one, stopping at a frame in `skip` or at the take's ends; false
// when no frame has one.
bool side_median(const double* dc, std::size_t nf, std::size_t from, int step, std::size_t count,
                 const std::vector<std::size_t>& skip, Eigen::Vector3d* out) {
    std::array<std::vector<double>, 3> v;
    for (long f = static_cast<long>(from); f >= 0 && f < static_cast<long>(nf) && v[0].size() < count; f += step) {
        const std::size_t g = static_cast<std::size_t>(f);
        if (std::binary_search(skip.begin(), skip.end(), g)) break;
        if (!std::isfinite(dc[3 * g])) continue;
        for (int c = 0; c < 3; ++c) v[static_cast<std::size_t>(c)].push_back(dc[3 * g + static_cast<std::size_t>(c)]);
    }
    if (v[0].empty()) return false;
    // The true median (the mean of the middle two for an even count): it
    // changes sign with the axis, so that the verdict does not depend on the
    // sign the canonical axes come with; the upper of the two would not.
    for (int c = 0; c < 3; ++c) {
        std::vector<double>& x = v[static_cast<std::size_t>(c)];
        const auto mid = x.begin() + static_cast<std::ptrdiff_t>(x.size() / 2);
        std::nth_element(x.begin(), mid, x.end());
        double m = *mid;
        if (x.size() % 2 == 0) m = 0.5 * (m + *std::max_element(x.begin(), mid));
        (*out)(c) = m;
    }
    return true;
}

// d of one marker at frame f (dc: 3 axes per frame).
inline Eigen::Vector3d d_at_frame(const double* dc, std::size_t f) {
    return Eigen::Vector3d(dc[3 * f], dc[3 * f + 1], dc[3 * f + 2]);
}

// The least-squares line through up to `count` consecutive present samples
// of a trajectory from frame `from` on in direction `dir` (+1 or -1),
// evaluated at frame `at`: where the marker's motion on that side carries
// it. One sample gives itself.
template <class Position>
Eigen::Vector3d side_line_at(const Position& position, std::size_t nf, std::size_t from, int dir, std::size_t count,
                             double at) {
    Eigen::Vector3d sum_p = Eigen::Vector3d::Zero(), sum_tp = Eigen::Vector3d::Zero();
    double n = 0.0, sum_t = 0.0, sum_tt = 0.0;
    for (std::size_t k = 0, f = from; k < count && f < nf; ++k, f += static_cast<std::size_t>(dir)) {
        const double* p = position(f);
        if (!p) break;
        const double t = static_cast<double>(f);
        const Eigen::Map<const Eigen::Vector3d> x(p);
        n += 1.0;
        sum_t += t;
        sum_tt += t * t;
        sum_p += x;
        sum_tp += t * x;
    }
    const double var = n * sum_tt - sum_t * sum_t;
    if (n < 2.0 || !(var > 0.0)) return sum_p / n;
    const Eigen::Vector3d slope = (n * sum_tp - sum_t * sum_p) / var;
    return (sum_p - slope * sum_t) / n + slope * at;
}

// How far a marker's trajectory steps across the run [a, b] beyond what its
// motion carries it: the distance, at the run's middle, between the lines
// through its samples just before and just after the run (up to
// kSideLineSamples each, so that one noisy sample does not decide). A spike
// on a moving marker comes back onto the line of its motion (a step within
// the noise); a trajectory that jumps onto another line keeps the jump.
//
// Eight samples a side average one sample's noise down about threefold and
// span 67-133 ms at 60-120 Hz, over which a walking marker's path is still
// nearly straight. With two a side, 3% of the 10 mm spikes planted into the
// AnimFace takes with 1 mm noise (docs/cleaning.md) go unrepaired; with
// eight, as many are repaired as without this test.
constexpr std::size_t kSideLineSamples = 8;

template <class Position>
double trajectory_step_across(const Position& position, std::size_t nf, std::size_t a, std::size_t b) {
    const double middle = 0.5 * static_cast<double>(a + b);
    return (side_line_at(position, nf, a - 1, -1, kSideLineSamples, middle) -
            side_line_at(position, nf, b + 1, +1, kSideLineSamples, middle))
            .norm();
}

// The velocity (per frame, forward in time) of a trajectory at its present
// sample `at`, from that sample and those beyond it on the side `dir` (-1:
// earlier frames, +1: later ones): the slope at `at` of the parabola through
// it and the next two (exact under constant acceleration), of the line
// through it and the next with only one, or `chord` with none.
template <class Position>
Eigen::Vector3d side_velocity(const Position& position, std::size_t nf, std::size_t at, int dir,
                              const Eigen::Vector3d& chord) {
    auto sample = [&](int k) -> const double* {
        const long g = static_cast<long>(at) + dir * k;
        return g >= 0 && g < static_cast<long>(nf) ? position(static_cast<std::size_t>(g)) : nullptr;
    };
    const double *x1 = sample(1), *x2 = x1 ? sample(2) : nullptr;
    if (!x1) return chord;
    const Eigen::Map<const Eigen::Vector3d> p0(position(at)), p1(x1);
    if (!x2) return -dir * (p0 - p1);
    return -dir * 0.5 * (3.0 * p0 - 4.0 * p1 + Eigen::Map<const Eigen::Vector3d>(x2));
}

// How far the marker's sample at frame f of the run [a, b] is off its own
// smooth motion between its samples around the run (-1 where it has no
// sample): the cubic that leaves a - 1 and reaches b + 1 at the velocities
// the trajectory has there (side_velocity; a side without them takes the
// line between the two samples, which the cubic then is where both lack
// them). A spike leaves this path and comes back; a fast, smooth motion
// (a golf club, a hand) bends away from the straight line between the run's
// sides by tens of millimetres in a few frames, and stays on it.
template <class Position>
double off_the_path_between_sides(const Position& position, std::size_t nf, std::size_t a, std::size_t b,
                                  std::size_t f) {
    const double* p = position(f);
    if (!p) return -1.0;
    const Eigen::Map<const Eigen::Vector3d> p0(position(a - 1)), p1(position(b + 1));
    const double span = static_cast<double>(b - a + 2), s = static_cast<double>(f - a + 1) / span;
    const Eigen::Vector3d chord = (p1 - p0) / span;
    const Eigen::Vector3d v0 = span * side_velocity(position, nf, a - 1, -1, chord),
                          v1 = span * side_velocity(position, nf, b + 1, +1, chord);
    // Cubic Hermite basis on [0, 1].
    const double s2 = s * s, s3 = s2 * s;
    const Eigen::Vector3d path =
            (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * v0 + (3 * s2 - 2 * s3) * p1 + (s3 - s2) * v1;
    return (Eigen::Map<const Eigen::Vector3d>(p) - path).norm();
}

// The step across (trajectory_step_across) a marker's trajectory usually
// makes at a single frame, beyond which a step is a jump: 3 times its median
// over up to 2000 frames spread over the take, or 0 with fewer than 10. Fast
// motion bends the side lines (a head turning at 3 Hz), and a step that the
// marker's motion makes all the time is no jump; 3 medians are past the
// 99.9th percentile of a 3-D Gaussian step's norm.
template <class Position>
double usual_step_across(const Position& position, std::size_t nf) {
    std::vector<double> steps;
    const std::size_t stride = std::max<std::size_t>(1, nf / 2000);
    for (std::size_t f = 1; f + 1 < nf; f += stride)
        if (position(f - 1) && position(f + 1)) steps.push_back(trajectory_step_across(position, nf, f, f));
    if (steps.size() < 10) return 0.0;
    std::nth_element(steps.begin(), steps.begin() + static_cast<std::ptrdiff_t>(steps.size() / 2), steps.end());
    return 3.0 * steps[steps.size() / 2];
}

// A run [a, b] of spike suspects inside the take comes back when d over it
// leaves the line between d on either side (d0 before, d1 after: the medians
// of up to `max_run` frames, so that one noisy sample does not decide) by
// more than d steps across it, |d1 - d0|: a change of level, however fast,
// never leaves the line between its two levels by more than the step, while
// a spike does during motion too. And the marker's own trajectory
// (`position(f)`: its sample, or null where missing) must leave its smooth
// motion between its samples around the run (off_the_path_between_sides)
// by more than half of `limit` (d's
// limit: the trajectory carries the noise of one sample where d carries its
// neighbours' too), and, for the same reason as d, by more than it steps
// across the run beyond its own motion (trajectory_step_across) where that
// step is a jump (beyond `usual_step`, usual_step_across): a trajectory that
// jumps onto another line (a label handed to another marker in the file, a
// sustained move) stays within that step.
template <class Position>
bool run_returns_between_its_sides(const double* dc, const Position& position, std::size_t nf, std::size_t a,
                                   std::size_t b, const Eigen::Vector3d& d0, const Eigen::Vector3d& d1, double limit,
                                   double usual_step) {
    double d_excursion = 0.0, p_excursion = 0.0;
    for (std::size_t f = a; f <= b; ++f) {
        const double t = static_cast<double>(f - a + 1) / static_cast<double>(b - a + 2);
        if (std::isfinite(dc[3 * f]))
            d_excursion = std::max(d_excursion, (d_at_frame(dc, f) - ((1 - t) * d0 + t * d1)).norm());
        p_excursion = std::max(p_excursion, off_the_path_between_sides(position, nf, a, b, f));
    }
    if (!((d1 - d0).norm() < d_excursion && p_excursion > 0.5 * limit)) return false;
    const double step = trajectory_step_across(position, nf, a, b);
    return !(step > p_excursion && step > usual_step);
}

// How far the trajectory's first sample in the run [a, b] is from where its
// motion before the run carries it (`entry`), and its last from where its
// motion after the run comes from (`exit`): one frame of the side's velocity
// (side_velocity) from the sample beside the run.
struct RunCrossings {
    double entry = 0.0, exit = 0.0;
};

template <class Position>
RunCrossings run_crossings(const Position& position, std::size_t nf, std::size_t a, std::size_t b) {
    const Eigen::Map<const Eigen::Vector3d> before(position(a - 1)), after(position(b + 1));
    const Eigen::Vector3d chord = (after - before) / static_cast<double>(b - a + 2);
    const Eigen::Vector3d into = before + side_velocity(position, nf, a - 1, -1, chord);
    const Eigen::Vector3d out_of = after - side_velocity(position, nf, b + 1, +1, chord);
    return {(Eigen::Map<const Eigen::Vector3d>(position(a)) - into).norm(),
            (Eigen::Map<const Eigen::Vector3d>(position(b)) - out_of).norm()};
}

// A spike leaves its trajectory's motion and comes back onto it, so both its
// crossings (run_crossings) are off that motion. A run whose one crossing is
// within the noise of the motion, and whose other is a jump far beyond it,
// continues one side's motion up to where the trajectory jumps onto another
// line (a label handed to another marker, a reconstruction that snaps), and
// does not come back. The bounds are in noise levels (measure_noise_level,
// the median 3-D second difference): on white noise a side's one-frame
// extrapolation errs by 1.3 of them at the median, and by more than 3 in
// fewer than one case in a hundred; no noise makes a 10-noise-level jump. A run with a sample missing
// at either end is judged by the other tests alone.
constexpr double kContinuesWithinNoiseLevels = 3.0, kJumpBeyondNoiseLevels = 10.0;

template <class Position>
bool run_continues_one_side(const Position& position, std::size_t nf, std::size_t a, std::size_t b,
                            double noise_level) {
    if (!(noise_level > 0.0) || !position(a) || !position(b)) return false;
    const RunCrossings c = run_crossings(position, nf, a, b);
    return std::min(c.entry, c.exit) < kContinuesWithinNoiseLevels * noise_level &&
           std::max(c.entry, c.exit) > kJumpBeyondNoiseLevels * noise_level;
}

// A run [a, b] at the take's first or last frames, with one side only
// (`beyond`, its d `base_d`), where nothing shows that the change comes back:
// it is a spike (a wild sample) only where, at each of its frames, both d
// and the marker's own trajectory jump beyond `limit` from that side. A
// closing eyelid makes a larger local deformation than its marker moves in
// a frame, so its trajectory stays within the limit of the sample beside it.
// A fast marker (an ankle in a stride, a club in a swing) can move farther
// than the limit in those frames, but along its motion: where the sample
// after `beyond` is present too, the trajectory must also leave the line
// through the two by more than the limit.
template <class Position>
bool run_is_wild_at_take_end(const double* dc, const Position& position, std::size_t nf, std::size_t a, std::size_t b,
                             std::size_t beyond, const Eigen::Vector3d& base_d, double limit) {
    const Eigen::Vector3d base_p = Eigen::Map<const Eigen::Vector3d>(position(beyond));
    const bool after = beyond > b;
    const std::size_t next = after ? beyond + 1 : beyond - 1;  // beyond - 1 wraps past 0, caught below
    const double* next_p = next < nf ? position(next) : nullptr;
    const Eigen::Vector3d step =
            next_p ? Eigen::Vector3d(base_p - Eigen::Map<const Eigen::Vector3d>(next_p)) : Eigen::Vector3d::Zero();
    for (std::size_t f = a; f <= b; ++f) {
        const double* p = position(f);
        if (!p || !std::isfinite(dc[3 * f]) || !((d_at_frame(dc, f) - base_d).norm() > limit)) return false;
        const Eigen::Map<const Eigen::Vector3d> x(p);
        const double frames_out = static_cast<double>(after ? beyond - f : f - beyond);
        if (!((x - base_p).norm() > limit) || !((x - (base_p + frames_out * step)).norm() > limit)) return false;
    }
    return true;
}

// Of a run [a, b] that comes back (run_returns_between_its_sides), appends
// to `kept` the frames where the marker's own trajectory is off its smooth
// motion between its samples around the run (off_the_path_between_sides)
// by more than `off`, and those where it has no sample. The neighbours'
// estimate can be off at the frames beside a spike too (on a body, where
// they are poor); where the trajectory runs on its path there, the sample
// is not part of the excursion.
template <class Position>
void keep_frames_off_the_path(const Position& position, std::size_t nf, std::size_t a, std::size_t b, double off,
                              std::vector<std::size_t>& kept) {
    for (std::size_t f = a; f <= b; ++f) {
        const double x = off_the_path_between_sides(position, nf, a, b, f);
        if (x < 0.0 || x > off) kept.push_back(f);
    }
}

// Of one marker's spike suspects (`frames`, ascending), keeps those in a
// short excursion that comes back (see DenoiseOptions::reject_spikes): each
// run of consecutive suspect frames, at most `max_run` long, with present
// samples on both sides that run_returns_between_its_sides, or at the take's
// first or last frames that run_is_wild_at_take_end.
template <class Position>
void keep_excursions_that_return(const double* dc, std::size_t nf, const Position& position, double limit,
                                 double noise_level, std::size_t max_run, std::vector<std::size_t>& frames) {
    std::vector<std::size_t> kept;
    double usual_step = -1.0;  // usual_step_across, once a run needs it
    for (std::size_t q = 0; q < frames.size();) {
        std::size_t end = q + 1;
        while (end < frames.size() && frames[end] == frames[end - 1] + 1) ++end;
        const std::size_t a = frames[q], b = frames[end - 1];
        const bool short_run = end - q <= max_run;
        Eigen::Vector3d d0, d1;
        const bool has_before =
                short_run && a > 0 && position(a - 1) && side_median(dc, nf, a - 1, -1, max_run, frames, &d0);
        const bool has_after =
                short_run && b + 1 < nf && position(b + 1) && side_median(dc, nf, b + 1, +1, max_run, frames, &d1);
        if (has_before && has_after) {
            if (!(usual_step >= 0.0)) usual_step = usual_step_across(position, nf);
            if (run_returns_between_its_sides(dc, position, nf, a, b, d0, d1, limit, usual_step) &&
                !run_continues_one_side(position, nf, a, b, noise_level))
                keep_frames_off_the_path(position, nf, a, b, 0.5 * limit, kept);
        } else if ((a == 0 && has_after && run_is_wild_at_take_end(dc, position, nf, a, b, b + 1, d1, limit)) ||
                   (b + 1 == nf && has_before && run_is_wild_at_take_end(dc, position, nf, a, b, a - 1, d0, limit))) {
            kept.insert(kept.end(), frames.begin() + static_cast<std::ptrdiff_t>(q),
                        frames.begin() + static_cast<std::ptrdiff_t>(end));
        }
        q = end;
    }
    frames.swap(kept);
}

// The mesh index of take column `column` (cols: mesh index -> take column).
std::size_t mesh_of_take_column(const std::vector<int>& cols, std::size_t column) {
    return static_cast<std::size_t>(std::find(cols.begin(), cols.end(), static_cast<int>(column)) - cols.begin());
}

// Appends sample (f, marker) to `out`'s runs: a run of the same marker and
// kind goes on while its frames follow one another.
void add_suspect_sample(std::vector<Suspect>& out, const std::string& marker, std::size_t f, double correction,
                        SuspectKind kind) {
    if (!out.empty()) {
        Suspect& last = out.back();
        if (last.marker == marker && last.kind == kind && last.first + last.length == f) {
            ++last.length;
            last.largest = std::max(last.largest, correction);
            return;
        }
    }
    out.push_back({marker, f, 1, correction, kind});
}

// The mean of the present values of x in [f - k, f + k] (NaN with none):
// smooth_series(x, "mean", k)[f], for a few f.
double window_mean(const double* x, std::size_t n, std::size_t f, int k) {
    const std::size_t a = f >= static_cast<std::size_t>(k) ? f - static_cast<std::size_t>(k) : 0;
    const std::size_t b = std::min(n, f + static_cast<std::size_t>(k) + 1);
    double sum = 0.0;
    std::size_t c = 0;
    for (std::size_t g = a; g < b; ++g)
        if (std::isfinite(x[g])) sum += x[g], ++c;
    return c ? sum / static_cast<double>(c) : kNaN;
}

// The median 3-D norm of a Gaussian's second difference, in standard
// deviations per coordinate: 1.5382 (Maxwell's median) times sqrt(6).
constexpr double kSecondDifferenceMedian = 1.5382 * 2.449489742783178;

// The noise of `count` series of `len` values (x[s len, + len), NaN where
// missing), taken three by three as the axes of one 3-D series: its
// standard deviation per coordinate, from the median 3-D second difference
// (the estimator of measure_noise_level, applied to the series filtered).
double series_noise_sigma(const std::vector<double>& x, std::size_t len, std::size_t count) {
    std::vector<float> jitter;
    for (std::size_t s = 0; s + 2 < count; s += 3) {
        const double* ax[3] = {&x[s * len], &x[(s + 1) * len], &x[(s + 2) * len]};
        for (std::size_t t = 1; t + 1 < len; ++t) {
            double sq = 0.0;
            for (const double* a : ax) {
                const double v = a[t - 1] - 2.0 * a[t] + a[t + 1];
                sq += v * v;
            }
            if (std::isfinite(sq)) jitter.push_back(static_cast<float>(std::sqrt(sq)));
        }
    }
    return upper_median(jitter) / kSecondDifferenceMedian;
}

// What a smoother does to white noise of unit variance, away from a run's
// ends, read from its response `h` to a unit impulse at h[centre]: `kept`,
// the share of a sample's own noise left in its output (the smoother's
// diagonal: Stein's degrees of freedom per sample), and `removed`, the
// variance of the correction it makes (the output minus the input).
struct NoiseResponse {
    double kept = 0.0, removed = 0.0;
};

NoiseResponse noise_response(const std::vector<double>& h, std::size_t centre) {
    NoiseResponse r;
    r.kept = h[centre];
    for (std::size_t t = 0; t < h.size(); ++t) {
        const double c = (std::isfinite(h[t]) ? h[t] : 0.0) - (t == centre ? 1.0 : 0.0);
        r.removed += c * c;
    }
    return r;
}

// A unit impulse at the centre of kImpulseHalf zeros on either side (far
// longer than the impulse response of any cutoff the rate allows).
constexpr std::size_t kImpulseHalf = 4096;
std::vector<double> unit_impulse() {
    std::vector<double> x(2 * kImpulseHalf + 1, 0.0);
    x[kImpulseHalf] = 1.0;
    return x;
}

NoiseResponse zero_phase_noise_response(const std::vector<Biquad>& sos) {
    std::vector<double> h = unit_impulse(), work;
    const double* const in[1] = {h.data()};
    double* const out[1] = {h.data()};
    filtfilt_runs<1>(sos, in, h.size(), out, work);
    return noise_response(h, kImpulseHalf);
}

// The 3-D norm, in standard deviations per coordinate, that Gaussian noise
// exceeds once in a million samples (chi with 3 degrees of freedom): a
// correction up to this many standard deviations of the correction that
// removing the measured noise makes is explained by that noise.
constexpr double kNoiseCorrectionTail = 5.54;

// The candidate cutoffs of CutoffChoice::kFromNoise, in Hz: kCutoffSteps
// steps, evenly spaced in log frequency, from kLowestCutoffHz (slower than
// any facial expression) to kHighestCutoffShare of the rate (just below
// Nyquist, where the filter leaves almost all of d as it is).
constexpr double kLowestCutoffHz = 0.5, kHighestCutoffShare = 0.45;
constexpr int kCutoffSteps = 32;

std::vector<double> candidate_cutoffs(double rate) {
    const double lo = std::min(kLowestCutoffHz, 0.25 * rate), hi = kHighestCutoffShare * rate;
    std::vector<double> out;
    for (int q = 0; q <= kCutoffSteps; ++q)
        out.push_back(lo * std::pow(hi / lo, static_cast<double>(q) / kCutoffSteps));
    return out;
}

// Of the candidate cutoffs, and of leaving the series as they are (0), the
// one whose filter of the series x (as for series_noise_sigma) has the
// least expected squared error against the series without their noise
// (white, `sigma` per coordinate), by Stein's unbiased risk estimate:
// |x - S x|^2 - n sigma^2 + 2 sigma^2 tr(S). Where the noise is small
// against the signal, no filter wins (even the highest cutoff rings at a
// step of the data by more than the noise it removes) and real motion stays
// as it is; where it is large, the cutoff drops to where the signal's
// spectrum meets the noise's.
double least_risk_cutoff(const std::vector<double>& x, std::size_t len, std::size_t count, double rate, int order,
                         double sigma, int threads) {
    std::size_t present = 0;
    for (const double v : x) present += std::isfinite(v);
    const std::vector<double> cutoffs = candidate_cutoffs(rate);
    std::vector<double> risks(cutoffs.size());
#pragma omp parallel for schedule(dynamic) num_threads(threads)
    for (std::size_t q = 0; q < cutoffs.size(); ++q) {
        const std::vector<Biquad> sos = butterworth_sections(rate, cutoffs[q], order);
        const double kept = zero_phase_noise_response(sos).kept;
        std::vector<double> y(len), work;
        double risk = 0.0;
        for (std::size_t s = 0; s < count; ++s) {
            const double* const in[1] = {&x[s * len]};
            double* const out[1] = {y.data()};
            filtfilt_runs<1>(sos, in, len, out, work);
            for (std::size_t t = 0; t < len; ++t)
                if (std::isfinite(in[0][t])) {
                    const double e = in[0][t] - y[t];
                    risk += e * e + sigma * sigma * (2.0 * kept - 1.0);
                }
        }
        risks[q] = risk;
    }
    // S = I: no residual, and tr(S) = n.
    double best = 0.0, best_risk = static_cast<double>(present) * sigma * sigma;
    for (std::size_t q = 0; q < cutoffs.size(); ++q)
        if (risks[q] < best_risk) best_risk = risks[q], best = cutoffs[q];
    return best;
}

constexpr detail::EnumName<DenoiseKernel> kDenoiseKernelNames[] = {
        {DenoiseKernel::kButterworth, "butterworth"},
        {DenoiseKernel::kMean, "mean"},
        {DenoiseKernel::kGaussian, "gaussian"},
        {DenoiseKernel::kSavgol, "savgol"},
        {DenoiseKernel::kButterworthGlobal, "butterworth_global"},
};

}  // namespace

const std::vector<std::string>& denoise_kernel_names() { return detail::enum_names_of<kDenoiseKernelNames>(); }

DenoiseKernel parse_denoise_kernel(const std::string& name) {
    return detail::parse_enum(kDenoiseKernelNames, name, "denoise kernel");
}

std::string to_string(DenoiseKernel kernel) { return detail::enum_name(kDenoiseKernelNames, kernel); }

std::vector<double> smooth_series(const std::vector<double>& x, const std::string& kernel, int half_width,
                                  int savgol_order) {
    return smooth_series(x, parse_denoise_kernel(kernel), half_width, savgol_order);
}

std::vector<double> smooth_series(const std::vector<double>& x, DenoiseKernel kernel, int half_width,
                                  int savgol_order) {
    const std::ptrdiff_t n = static_cast<std::ptrdiff_t>(x.size()), k = half_width;
    std::vector<double> y(x.size(), kNaN);
    if (kernel == DenoiseKernel::kMean) {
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
    if (kernel == DenoiseKernel::kGaussian) {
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
    if (kernel == DenoiseKernel::kSavgol) {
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
    throw std::invalid_argument("smooth_series smooths over a window (mean, gaussian or savgol), not with '" +
                                to_string(kernel) + "'");
}

namespace {

// The temporal filter of d: the kernel and its settings, and for the
// butterworth kernels the filter's sections (replaced where the cutoff is
// chosen from the noise).
struct TemporalFilter {
    DenoiseKernel kernel = DenoiseKernel::kButterworth;
    bool butter = false;
    int k = 0, savgol_order = 0;
    std::size_t nf = 0;
    std::vector<Biquad> sos;

    // x[0, nf) smoothed in place; work: scratch.
    void smooth(double* x, std::vector<double>& work) const {
        if (butter) {
            double* const series[1] = {x};
            filtfilt_runs<1>(sos, series, nf, series, work);
            return;
        }
        work.assign(x, x + nf);
        const std::vector<double> y = smooth_series(work, kernel, k, savgol_order);
        std::copy(y.begin(), y.end(), x);
    }
};

// A correction of marker m's sample at frame f, for DenoiseReport::largest_correction.
void note_correction(DenoiseReport& rep, std::size_t m, std::size_t f, double size) {
    if (size > rep.largest_correction[m]) rep.largest_correction[m] = size, rep.largest_correction_frame[m] = f;
}

// butterworth_global: each coordinate of each marker filtered over time as
// it is, without the neighbors' estimate.
void denoise_globally(Take& take, const TemporalFilter& filter, DenoiseReport& rep) {
    const std::size_t nf = take.num_frames(), nm = take.num_markers();
    std::vector<double> series(nf), work;
    std::vector<Eigen::Vector3d> captured(nf);
    for (std::size_t m = 0; m < nm; ++m) {
        std::vector<std::uint8_t> here(nf);
        for (std::size_t f = 0; f < nf; ++f) here[f] = take.present(f, m), captured[f] = take.at(f, m);
        for (int c = 0; c < 3; ++c) {
            for (std::size_t f = 0; f < nf; ++f) series[f] = take.at(f, m)(c);
            filter.smooth(series.data(), work);
            for (std::size_t f = 0; f < nf; ++f)
                if (here[f]) take.at(f, m)(c) = series[f];
        }
        for (std::size_t f = 0; f < nf; ++f)
            if (here[f]) {
                take.flags()[f * nm + m] |= kFiltered, ++rep.filtered;
                note_correction(rep, m, f, (take.at(f, m) - captured[f]).norm());
            }
    }
}

// Per sample (mesh order), bits: kSpike, judged a spike (the captured
// value then counts as missing); kUpdated, changed by this round; kKept,
// changed by the last round accepted; kSuspect and kBadRepair, left as
// captured by the write-back (a correction beyond the bound, a spike
// repair that does not mend it).
constexpr std::uint8_t kSpike = 1, kUpdated = 2, kKept = 4, kSuspect = 8, kBadRepair = 16;
constexpr float kNaNf = std::numeric_limits<float>::quiet_NaN();

// The block layout. The spike test and the rounds work on markers in
// blocks of at most kMaxBlock (markers [b block, min(mm, (b + 1) block))),
// so that a block's samples, which are stored together, are read and
// written in one pass over the take; as many blocks for each thread, and
// of equal size where possible. The result does not depend on the blocks.
// The position arrays hold block b's samples together, frame after frame
// and marker after marker: sample (f, i) of the block of markers [i0, i1)
// at (i0 nf + f (i1 - i0) + i - i0) 3.
constexpr std::size_t kMaxBlock = 8;

struct BlockLayout {
    std::size_t nf = 0, mm = 0, blocks = 1, block = 0;
    // slot(f, i) = block_slot(i's block, f, i) = slot_base[i] + f slot_step[i],
    // without a division per sample.
    std::vector<std::size_t> slot_base, slot_step;

    BlockLayout(std::size_t frames, std::size_t markers, std::size_t nth) : nf(frames), mm(markers) {
        blocks = std::max<std::size_t>(1, nth * ((mm + nth * kMaxBlock - 1) / (nth * kMaxBlock)));
        block = (mm + blocks - 1) / blocks;
        slot_base.resize(mm);
        slot_step.resize(mm);
        for (std::size_t i = 0; i < mm; ++i) {
            const std::size_t i0 = i / block * block, i1 = std::min(mm, i0 + block);
            slot_base[i] = block_slot(i0, i1, 0, i);
            slot_step[i] = block_slot(i0, i1, 1, i) - slot_base[i];
        }
    }
    std::size_t block_slot(std::size_t i0, std::size_t i1, std::size_t f, std::size_t i) const {
        return (i0 * nf + f * (i1 - i0) + (i - i0)) * 3;
    }
    std::size_t slot(std::size_t f, std::size_t i) const { return slot_base[i] + f * slot_step[i]; }
    // The markers [*i0, *i1) of block blk.
    void markers_of(std::size_t blk, std::size_t* i0, std::size_t* i1) const {
        *i0 = std::min(mm, blk * block);
        *i1 = std::min(mm, *i0 + block);
    }
};

// A thread's buffers, kept from one pass over the blocks to the next.
struct BlockBuffers {
    std::vector<double> d, work;
    std::vector<std::pair<double*, double>> bridge;
};

// The working memory of denoise_in_place: `take` is read as the captured
// data until the write-back, which writes the result into it (the spikes
// are kept in a mask until then). Two position arrays in mesh order (the
// current positions and the estimates, which each round overwrites with
// the next positions), the head's rotation per frame and byte masks; d is
// computed from them per marker, where it is smoothed or judged.
struct DenoiseState {
    Take& take;
    const DenoiseOptions& o;
    const MarkerMesh& mesh;
    TemporalFilter filter;
    std::size_t nf, nm;
    const std::vector<int> cols;  // mesh index -> take column
    const std::size_t mm;
    const LocalPredictor pred;
    const int threads;
    std::vector<std::uint8_t> state;  // the bits above, at f mm + i
    const BlockLayout layout;
    // cur: the positions the neighbors' estimates are taken from in this
    // round; est: the estimates p^, then the round's next positions. Both
    // are kept as float offsets from the take's sample (NaN: none), which
    // is finite wherever they are: the offsets are local deformations of a
    // few millimetres, kept to about 1e-7 of that, and the two arrays cost
    // one position array between them instead of two.
    // Allocated uninitialized and first written in parallel (clear_positions):
    // the kernel clears a fresh page where it is first touched, and for a
    // long take that clearing (hundreds of MB) would otherwise run on one core.
    std::unique_ptr<float[]> cur, est;
    // The head's rotation per frame (all present markers onto the reference).
    // d is smoothed, and spikes are judged, in the head's axes: averaging d
    // in global axes while the head turns would shrink it, and the clean
    // would depend on how the head moved.
    std::vector<Eigen::Matrix3d> head;
    std::vector<BlockBuffers> block_buffers;  // per thread

    DenoiseState(Take& take_in, const DenoiseOptions& options, const MarkerMesh& mesh_in, TemporalFilter&& f)
        : take(take_in),
          o(options),
          mesh(mesh_in),
          filter(std::move(f)),
          nf(take.num_frames()),
          nm(take.num_markers()),
          cols(mesh_to_take_columns(mesh, take)),
          mm(cols.size()),
          pred(mesh, parse_frame_method(o.frame_method), parse_weighting(o.weighting)),
          threads(o.threads > 0 ? o.threads : omp_get_max_threads()),
          state(nf * mm, 0),
          layout(nf, mm, static_cast<std::size_t>(threads)),
          cur(new float[nf * mm * 3]),
          est(new float[nf * mm * 3]),
          head(nf, Eigen::Matrix3d::Identity()),
          block_buffers(static_cast<std::size_t>(threads)) {}

    // The take's sample (f, i) in mesh order (it is not written until the end).
    const double* raw(std::size_t f, std::size_t i) const {
        return take.positions_data() + (f * nm + static_cast<std::size_t>(cols[i])) * 3;
    }
    // The captured position, or null where missing or a spike.
    const double* cap(std::size_t f, std::size_t i) const {
        const double* p = raw(f, i);
        return (state[f * mm + i] & kSpike) || !detail::finite3(p) ? nullptr : p;
    }
    std::size_t slot(std::size_t f, std::size_t i) const { return layout.slot(f, i); }
    // Eq. 4: d = p - p^ (minus the estimate's offset from the captured
    // sample), in the head's axes; false where either is missing. An
    // estimate is finite only where the take's sample is (compute_frames),
    // so cap(f, i) is the spike bit here. `at`: the sample's slot(f, i).
    bool local_d(std::size_t f, std::size_t i, std::size_t at, Eigen::Vector3d* out) const {
        const float* ph = &est[at];
        if ((state[f * mm + i] & kSpike) || !std::isfinite(ph[0])) return false;
        *out = -(head[f].transpose() * Eigen::Map<const Eigen::Vector3f>(ph).cast<double>());
        return true;
    }
};

// cur: 0 where the take has a sample, NaN elsewhere; est: NaN.
void clear_positions(DenoiseState& s) {
    const std::size_t nf = s.nf, mm = s.mm;
#pragma omp parallel for schedule(static) num_threads(s.threads)
    for (std::size_t f = 0; f < nf; ++f)
        for (std::size_t i = 0; i < mm; ++i) {
            const bool here = detail::finite3(s.raw(f, i));
            const std::size_t at = s.slot(f, i);
            for (std::size_t c = 0; c < 3; ++c) {
                s.cur[at + c] = here ? 0.0f : kNaNf;
                s.est[at + c] = kNaNf;
            }
        }
}

void fit_head_rotations(DenoiseState& s) {
    const std::size_t nf = s.nf, mm = s.mm;
#pragma omp parallel for schedule(static) num_threads(s.threads)
    for (std::size_t f = 0; f < nf; ++f) {
        // Kept per thread: a frame usually has as many markers as the last.
        thread_local std::vector<int> ids_tls;
        std::vector<int>& ids = ids_tls;  // (one lookup of the thread's storage)
        ids.clear();
        for (std::size_t i = 0; i < mm; ++i)
            if (s.cap(f, i)) ids.push_back(static_cast<int>(i));
        Eigen::Matrix3d r;
        Eigen::Vector3d t;
        if (detail::fit_rigid_pairs(
                    ids.size(),
                    [&](std::size_t q) { return Eigen::Vector3d(s.mesh.reference().row(ids[q]).transpose()); },
                    [&](std::size_t q) {
                        return Eigen::Vector3d(
                                Eigen::Map<const Eigen::Vector3d>(s.cap(f, static_cast<std::size_t>(ids[q]))));
                    },
                    &r, &t))
            s.head[f] = r;
    }
}

// The neighbour estimator. Eq. 4 for every present sample of the frames
// fr[0, n) (n <= 4): p^ from the neighbors only (NaN where it has too few),
// into est. kInFrames: the neighbors' rotations fitted with the marker
// itself among their neighbors (DenoiseOptions::target_in_frames); spikes
// are always judged without it (kLeaveOut), where a spike cannot pull its
// own estimate. kBoth: both, from one gathering of each neighborhood's
// sums: the first into est, the second into cur (each frame's cur is read
// before it is written). The neighbors' positions are the take's plus cur,
// or where `captured` (cur holding something else) the captured data,
// spikes out.
enum class Fits { kLeaveOut, kInFrames, kBoth };

void compute_frames(DenoiseState& s, const std::size_t* fr, std::size_t n, Fits fits, bool captured) {
    const std::size_t mm = s.mm;
    thread_local detail::FrameBatch batch_tls;
    detail::FrameBatch& batch = batch_tls;  // (one lookup of the thread's storage)
    batch.resize(mm);
    for (std::size_t k = 0; k < n; ++k) {
        const std::size_t f = fr[k];
        double* const pk = batch.positions(k);
        std::uint8_t* const wk = batch.want(k);
        for (std::size_t i = 0; i < mm; ++i) {
            const double* r = s.raw(f, i);
            wk[i] = detail::finite3(r);
            const bool spike = captured && (s.state[f * mm + i] & kSpike);
            for (std::size_t q = 0; q < 3; ++q)
                pk[3 * i + q] =
                        wk[i] && !spike ? r[q] + (captured ? 0.0 : static_cast<double>(s.cur[s.slot(f, i) + q])) : kNaN;
        }
    }
    if (fits == Fits::kBoth)
        batch.predict_both(s.pred, n);
    else
        batch.predict(s.pred, n, fits == Fits::kInFrames);
    // The estimates as offsets from the take's samples, NaN where none.
    auto put = [&](float* to, std::size_t k, const double* ek, const int* ck) {
        const std::size_t f = fr[k];
        const std::uint8_t* const wk = batch.want(k);
        for (std::size_t i = 0; i < mm; ++i) {
            float* ph = to + s.slot(f, i);
            const bool ok = wk[i] && ck[i] >= s.o.min_neighbors;
            const double* r = s.raw(f, i);
            for (std::size_t q = 0; q < 3; ++q) ph[q] = ok ? static_cast<float>(ek[3 * i + q] - r[q]) : kNaNf;
        }
    };
    for (std::size_t k = 0; k < n; ++k) {
        put(s.est.get(), k, batch.estimates(k), batch.counts(k));
        if (fits == Fits::kBoth) put(s.cur.get(), k, batch.estimates_in_frames(k), batch.counts_in_frames(k));
    }
}

// Every frame (or those listed in `only`), four frames at a time (the
// SIMD lanes of predict_all for several frames; each frame's estimates
// are the same whichever frames share its lanes).
void compute_all(DenoiseState& s, const std::vector<std::size_t>* only, Fits fits) {
    const std::size_t count = only ? only->size() : s.nf, groups = (count + 3) / 4;
#pragma omp parallel for schedule(static) num_threads(s.threads)
    for (std::size_t q = 0; q < groups; ++q) {
        std::size_t fr[4];
        const std::size_t n = std::min<std::size_t>(4, count - 4 * q);
        for (std::size_t k = 0; k < n; ++k) fr[k] = only ? (*only)[4 * q + k] : 4 * q + k;
        compute_frames(s, fr, n, fits, false);
    }
}

// d of every marker as the first round sees it, where the cutoff is
// chosen: series of `len` frames (3 per marker and chunk, NaN where
// missing), the whole take or, for a long one, chunks of it spread
// evenly over it.
std::vector<double> sample_first_round_d(const DenoiseState& s, std::size_t* len, std::size_t* count) {
    const std::size_t nf = s.nf, mm = s.mm;
    // At most about kCutoffValues values (16 MB), in chunks of kChunkFrames.
    constexpr std::size_t kCutoffValues = std::size_t{1} << 21, kChunkFrames = 1024;
    const std::size_t frames_held = std::max(kChunkFrames, kCutoffValues / (3 * std::max<std::size_t>(mm, 1)));
    const std::size_t chunks = nf > frames_held ? frames_held / kChunkFrames : 1;
    *len = chunks == 1 ? nf : kChunkFrames;
    *count = chunks * mm * 3;
    std::vector<double> x(*count * *len, kNaN);
    Eigen::Vector3d v;
    for (std::size_t q = 0; q < chunks; ++q) {
        const std::size_t first = chunks == 1 ? 0 : q * (nf - *len) / (chunks - 1);
        for (std::size_t i = 0; i < mm; ++i)
            for (std::size_t t = 0; t < *len; ++t)
                if (s.local_d(first + t, i, s.slot(first + t, i), &v))
                    for (std::size_t c = 0; c < 3; ++c)
                        x[((q * mm + i) * 3 + c) * *len + t] = v(static_cast<Eigen::Index>(c));
    }
    return x;
}

// Spike rejection. A suspect: |d - temporal median of d| (the sample
// itself left out) beyond the marker's robust limit.
struct SpikeSuspect {
    std::size_t i = 0, f = 0;
    double size = 0.0, limit = 0.0;
    Eigen::Vector3d median = Eigen::Vector3d::Zero();
};

// The spike test's view of d. d is judged in the reference pose's
// principal axes: a per-axis median is not rotation-equivariant, and in
// these axes (which turn with the capture, up to a sign per axis, which
// the median keeps) the verdict does not depend on how the capture was
// oriented.
struct SpikeTest {
    const DenoiseState& s;
    const int w;               // the median's half window
    const double noise_level;  // the take's (DenoiseReport::noise_level)
    Eigen::Matrix3d canon = Eigen::Matrix3d::Identity();

    SpikeTest(const DenoiseState& state, int half_window, double noise) : s(state), w(half_window), noise_level(noise) {
        const RowMatrixX3d& ref = s.mesh.reference();
        const Eigen::RowVector3d mean = ref.colwise().mean();
        const Eigen::Matrix3d cov = (ref.rowwise() - mean).transpose() * (ref.rowwise() - mean);
        const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
        if (eig.info() == Eigen::Success) canon = eig.eigenvectors().transpose();
    }
    bool canonical_at(std::size_t f, std::size_t i, std::size_t at, Eigen::Vector3d* out) const {
        if (!s.local_d(f, i, at, out)) return false;
        *out = canon * *out;
        return true;
    }
    bool canonical(std::size_t f, std::size_t i, Eigen::Vector3d* out) const {
        return canonical_at(f, i, s.slot(f, i), out);
    }

    // Marker i's suspects, into out, from its d in canonical axes, dc[3 f + c]
    // (NaN where missing); r, median, valid: scratch.
    void find_suspects(std::size_t i, const double* dc, std::vector<double>& r, std::vector<double>& median,
                       std::vector<double>& valid, std::vector<SpikeSuspect>& out) const {
        const std::size_t nf = s.nf;
        r.resize(nf);
        median.resize(3 * nf);
        window_medians(dc, nf, w, r.data(), median.data());
        valid.clear();
        for (const double x : r)
            if (std::isfinite(x)) valid.push_back(x);
        if (valid.size() < 10) return;
        std::nth_element(valid.begin(), valid.begin() + static_cast<std::ptrdiff_t>(valid.size() / 2), valid.end());
        // The median of a 3-D Gaussian's norm (Maxwell) is 1.5382 sigma.
        const double sigma = valid[valid.size() / 2] / 1.5382;
        const double limit = std::max(s.o.spike_z * sigma, s.o.spike_min * s.mesh.mean_edge_length());
        std::vector<std::size_t> over;
        for (std::size_t f = 0; f < nf; ++f)
            if (std::isfinite(r[f]) && r[f] > limit) over.push_back(f);
        // The marker's own trajectory is its captured samples: a fill's
        // estimate beside a sample (an edge gap extrapolated on a body)
        // says nothing of whether the sample came back.
        const auto captured_sample = [&](std::size_t f) -> const double* {
            const std::size_t c = static_cast<std::size_t>(s.cols[i]);
            return detail::finite3(s.raw(f, i)) && !(s.take.flags()[f * s.nm + c] & kFilled) ? s.raw(f, i) : nullptr;
        };
        keep_excursions_that_return(dc, nf, captured_sample, limit, noise_level, static_cast<std::size_t>(w), over);
        for (const std::size_t f : over)
            out.push_back({i, f, r[f], limit, Eigen::Map<const Eigen::Vector3d>(&median[3 * f])});
    }
};

// Every marker's suspects, block by block in parallel.
std::vector<std::vector<SpikeSuspect>> find_all_suspects(DenoiseState& s, const SpikeTest& test) {
    const std::size_t nf = s.nf, mm = s.mm;
    const BlockLayout& layout = s.layout;
    std::vector<std::vector<SpikeSuspect>> suspects(mm);
#pragma omp parallel num_threads(s.threads)
    {
        BlockBuffers& buf = s.block_buffers[static_cast<std::size_t>(omp_get_thread_num())];
        buf.d.resize(layout.block * 3 * nf);
        std::vector<double> r, median, valid;
#pragma omp for schedule(dynamic)
        for (std::size_t blk = 0; blk < layout.blocks; ++blk) {
            std::size_t i0 = 0, i1 = 0;
            layout.markers_of(blk, &i0, &i1);
            // The block's d in canonical axes, NaN where missing: marker
            // i0 + q's at frame f is buf.d[3 (q nf + f), + 3).
            Eigen::Vector3d v;
            for (std::size_t f = 0; f < nf; ++f)
                for (std::size_t i = i0; i < i1; ++i) {
                    double* const at = buf.d.data() + 3 * ((i - i0) * nf + f);
                    if (!test.canonical_at(f, i, layout.block_slot(i0, i1, f, i), &v)) v.setConstant(kNaN);
                    for (int c = 0; c < 3; ++c) at[c] = v(c);
                }
            for (std::size_t i = i0; i < i1; ++i)
                test.find_suspects(i, buf.d.data() + 3 * (i - i0) * nf, r, median, valid, suspects[i]);
        }
    }
    return suspects;
}

// A spike also throws off its neighbors' estimates, and so their d: per
// frame, the worst suspect (relative to its limit) is a spike; it is taken
// out, the frame recomputed, and the other suspects judged again, until
// none is left. Frames are independent: in parallel. `frames`: those with
// a suspect; accepted[q]: the spikes of frames[q].
void judge_suspects_per_frame(DenoiseState& s, const SpikeTest& test,
                              const std::vector<std::vector<SpikeSuspect>>& suspects, std::vector<std::size_t>& frames,
                              std::vector<std::vector<SpikeSuspect>>& accepted) {
    const std::size_t nf = s.nf, mm = s.mm;
    std::vector<std::vector<SpikeSuspect>> in_frame(nf);
    for (std::size_t i = 0; i < mm; ++i)
        for (const SpikeSuspect& sp : suspects[i]) in_frame[sp.f].push_back(sp);
    for (std::size_t f = 0; f < nf; ++f)
        if (!in_frame[f].empty()) frames.push_back(f);
    accepted.resize(frames.size());
#pragma omp parallel for schedule(dynamic) num_threads(s.threads)
    for (std::size_t q = 0; q < frames.size(); ++q) {
        const std::size_t f = frames[q];
        std::vector<SpikeSuspect> left = in_frame[f];
        while (!left.empty()) {
            const auto worst =
                    std::max_element(left.begin(), left.end(), [](const SpikeSuspect& a, const SpikeSuspect& b) {
                        return a.size / a.limit < b.size / b.limit ||
                               (a.size / a.limit == b.size / b.limit && a.i > b.i);
                    });
            const SpikeSuspect sp = *worst;
            left.erase(worst);
            accepted[q].push_back(sp);
            // Only this thread touches frame f.
            s.state[f * mm + sp.i] |= kSpike;
            if (left.empty()) break;
            compute_frames(s, &f, 1, Fits::kLeaveOut, true);
            std::vector<SpikeSuspect> still;
            Eigen::Vector3d dc;
            for (SpikeSuspect s2 : left) {
                if (!test.canonical(f, s2.i, &dc)) continue;
                s2.size = (dc - s2.median).norm();
                if (s2.size > s2.limit) still.push_back(s2);
            }
            left.swap(still);
        }
    }
}

// Without the spikes, the neighbors' estimates at those frames (each of
// `frames` has one) change. With `both`, the rounds' estimates of the other
// frames are in cur: they become est, and cur the current positions again
// (the captured data, spikes out).
void take_spikes_out(DenoiseState& s, bool both, const std::vector<std::vector<SpikeSuspect>>& accepted) {
    const std::size_t nf = s.nf, mm = s.mm;
    if (both) {
        s.cur.swap(s.est);
#pragma omp parallel for schedule(static) num_threads(s.threads)
        for (std::size_t f = 0; f < nf; ++f)
            for (std::size_t i = 0; i < mm; ++i) {
                const bool here = s.cap(f, i) != nullptr;
                const std::size_t at = s.slot(f, i);
                for (std::size_t c = 0; c < 3; ++c) s.cur[at + c] = here ? 0.0f : kNaNf;
            }
    } else {
#pragma omp parallel for schedule(static) num_threads(s.threads)
        for (std::size_t q = 0; q < accepted.size(); ++q)
            for (const SpikeSuspect& sp : accepted[q])
                for (std::size_t c = 0; c < 3; ++c) s.cur[s.slot(sp.f, sp.i) + c] = kNaNf;
    }
}

// The spike test: marks the spikes in s.state, reports them, and leaves est
// holding the first round's estimates without them. `both`: the first
// estimates were computed with Fits::kBoth.
void reject_spikes(DenoiseState& s, bool both, DenoiseReport& rep) {
    const SpikeTest test(s, std::max(s.filter.k, 2), rep.noise_level);
    const std::vector<std::vector<SpikeSuspect>> suspects = find_all_suspects(s, test);
    std::vector<std::size_t> frames;
    std::vector<std::vector<SpikeSuspect>> accepted;
    judge_suspects_per_frame(s, test, suspects, frames, accepted);
    std::vector<std::vector<Spike>> found(s.mm);
    for (std::size_t q = 0; q < frames.size(); ++q)
        for (const SpikeSuspect& sp : accepted[q])
            found[sp.i].push_back({s.take.names()[static_cast<std::size_t>(s.cols[sp.i])], sp.f, sp.size, false});
    // Reported in marker order, then frame order.
    for (std::size_t i = 0; i < s.mm; ++i)
        for (const Spike& sp : found[i]) rep.spikes.push_back(sp);
    take_spikes_out(s, both, accepted);
    compute_all(s, &frames, s.o.target_in_frames ? Fits::kInFrames : Fits::kLeaveOut);
}

// The noise of d chooses the cutoff, and bounds the corrections from below
// by what removing it takes (in the write-back, with the take's noise level).
void choose_cutoff_from_d_noise(DenoiseState& s, DenoiseReport& rep) {
    const DenoiseOptions& o = s.o;
    TemporalFilter& filter = s.filter;
    const double rate = s.take.rate();
    std::size_t len = 0, count = 0;
    const std::vector<double> d = sample_first_round_d(s, &len, &count);
    rep.d_noise = series_noise_sigma(d, len, count);
    if (filter.kernel == DenoiseKernel::kButterworth && !(o.cutoff_hz > 0.0) &&
        o.cutoff_choice == CutoffChoice::kFromNoise) {
        rep.cutoff_hz = least_risk_cutoff(d, len, count, rate, o.butterworth_order, rep.d_noise, s.threads);
        if (rep.cutoff_hz > 0.0) filter.sos = butterworth_sections(rate, rep.cutoff_hz, o.butterworth_order);
    }
    NoiseResponse response;
    if (filter.butter && rep.cutoff_hz == 0.0) {
        response = NoiseResponse{1.0, 0.0};
    } else if (filter.butter) {
        response = zero_phase_noise_response(filter.sos);
    } else {
        const std::vector<double> h = smooth_series(unit_impulse(), filter.kernel, filter.k, o.savgol_order);
        response = noise_response(h, kImpulseHalf);
    }
    rep.noise_correction = kNoiseCorrectionTail * rep.d_noise * std::sqrt(response.removed);
}

// d of the block of markers [i0, i1): marker i0 + q, axis c at
// d[(3 q + c) nf, + nf), NaN where missing.
void gather_block_d(const DenoiseState& s, std::size_t i0, std::size_t i1, double* d) {
    const std::size_t nf = s.nf;
    Eigen::Vector3d di;
    for (std::size_t f = 0; f < nf; ++f)
        for (std::size_t i = i0; i < i1; ++i) {
            double* const di_f = d + 3 * (i - i0) * nf + f;
            if (s.local_d(f, i, s.layout.block_slot(i0, i1, f, i), &di))
                for (std::size_t c = 0; c < 3; ++c) di_f[c * nf] = di(static_cast<Eigen::Index>(c));
            else
                for (std::size_t c = 0; c < 3; ++c) di_f[c * nf] = kNaN;
        }
}

// The block's d (gather_block_d) smoothed in its place.
void smooth_block_d(const DenoiseState& s, std::size_t markers, double cutoff_hz, BlockBuffers& buf) {
    const std::size_t nf = s.nf;
    const TemporalFilter& filter = s.filter;
    double* const d = buf.d.data();
    for (std::size_t q = 0; q < markers; ++q) {
        double* const x[3] = {d + 3 * q * nf, d + (3 * q + 1) * nf, d + (3 * q + 2) * nf};
        if (!filter.butter) {
            for (double* xc : x) filter.smooth(xc, buf.work);
            continue;
        }
        // filtfilt leaves the frames without d (spikes) empty:
        // they are bridged from the unsmoothed d around them.
        buf.bridge.clear();
        for (int c = 0; c < 3; ++c)
            for (std::size_t f = 0; f < nf; ++f)
                if (!std::isfinite(x[c][f]))
                    buf.bridge.push_back({x[c] + f, window_mean(x[c], nf, f, std::max(filter.k, 2))});
        if (cutoff_hz > 0.0) filtfilt_runs<3>(filter.sos, x, nf, x, buf.work);
        for (const auto& [at, v] : buf.bridge) *at = v;
    }
}

// Eq. 6 for the block: the next positions p^ + S(d) over est (cur where
// there is none), marked kUpdated; per marker, the sum over its frames (in
// frame order) of the squared change, and the count of changed samples.
void put_block_d_back(DenoiseState& s, std::size_t i0, std::size_t i1, const double* d, std::vector<double>& change_of,
                      std::vector<double>& changed_of) {
    const std::size_t nf = s.nf, mm = s.mm;
    // Summed here, not in change_of, which the other threads' blocks share cache lines with.
    std::array<double, kMaxBlock> change{}, changed{};
    for (std::size_t f = 0; f < nf; ++f)
        for (std::size_t i = i0; i < i1; ++i) {
            const double* const db_f = d + 3 * (i - i0) * nf + f;
            const std::size_t at = s.layout.block_slot(i0, i1, f, i);
            float* nx = &s.est[at];
            const float* cu = &s.cur[at];
            const Eigen::Vector3d db(db_f[0], db_f[nf], db_f[2 * nf]);
            // The estimate is finite only where the take's sample is present.
            const bool ok = std::isfinite(nx[0]) && std::isfinite(db(0));
            std::uint8_t& st = s.state[f * mm + i];
            st = static_cast<std::uint8_t>(ok ? (st | kUpdated) : (st & ~kUpdated));
            if (!ok) {
                std::copy_n(cu, 3, nx);
                continue;
            }
            const Eigen::Vector3d back = s.head[f] * db;
            for (int c = 0; c < 3; ++c) {
                nx[c] = static_cast<float>(static_cast<double>(nx[c]) + back(c));
                if (std::isfinite(cu[c])) {
                    const double dc = static_cast<double>(nx[c]) - static_cast<double>(cu[c]);
                    change[i - i0] += dc * dc;
                }
            }
            changed[i - i0] += 1.0;
        }
    for (std::size_t i = i0; i < i1; ++i) change_of[i] = change[i - i0], changed_of[i] = changed[i - i0];
}

// One smoothing round over every block, in parallel: per marker, the next
// positions overwrite the estimates.
void smooth_round(DenoiseState& s, double cutoff_hz, std::vector<double>& change_of, std::vector<double>& changed_of) {
    const BlockLayout& layout = s.layout;
#pragma omp parallel num_threads(s.threads)
    {
        BlockBuffers& buf = s.block_buffers[static_cast<std::size_t>(omp_get_thread_num())];
        buf.d.resize(layout.block * 3 * s.nf);
#pragma omp for schedule(dynamic)
        for (std::size_t blk = 0; blk < layout.blocks; ++blk) {
            std::size_t i0 = 0, i1 = 0;
            layout.markers_of(blk, &i0, &i1);
            gather_block_d(s, i0, i1, buf.d.data());
            smooth_block_d(s, i1 - i0, cutoff_hz, buf);
            put_block_d_back(s, i0, i1, buf.d.data(), change_of, changed_of);
        }
    }
}

// The smoothing rounds, Eqs. 5-6 repeated: smooth d over time and put it
// back on the estimate. After them, cur holds the result's offsets and
// kKept marks the samples the last accepted round changed.
void smoothing_rounds(DenoiseState& s, DenoiseReport& rep, const ProgressFn& progress) {
    const DenoiseOptions& o = s.o;
    const std::size_t nf = s.nf, mm = s.mm;
    std::vector<double> change_of(mm), changed_of(mm);
    double last_change = std::numeric_limits<double>::infinity();
    ProgressTicker ticker(progress, "denoise", static_cast<std::size_t>(o.iterations) * nf);
    for (int round = 0; round < o.iterations; ++round) {
        ticker.tick(static_cast<std::size_t>(round) * nf);
        if (round > 0) compute_all(s, nullptr, o.target_in_frames ? Fits::kInFrames : Fits::kLeaveOut);
        smooth_round(s, rep.cutoff_hz, change_of, changed_of);
        // Sums added in marker order: the same for any thread count.
        double change = 0.0, changed = 0.0;
        for (std::size_t i = 0; i < mm; ++i) change += change_of[i], changed += changed_of[i];
        // Each round's update must shrink: where the neighbor extrapolation of
        // a mesh amplifies some mode, the rounds would diverge. Stop there and
        // keep the previous round.
        change = changed > 0.0 ? std::sqrt(change / changed) : 0.0;
        if (round >= 2 && change > last_change) break;
        last_change = change;
        s.cur.swap(s.est);
        for (std::uint8_t& st : s.state) st = static_cast<std::uint8_t>((st & kUpdated) ? (st | kKept) : (st & ~kKept));
        rep.iterations = round + 1;
    }
}

// A repair that ends this many noise levels from the trajectory mends its
// sample whatever it started at (3: on the AnimFace takes the repairs
// end within 2, the ones refused on c3d.org's virtual points at 7-8).
constexpr double kMendedWithinNoiseLevels = 3.0;

// A spike's repair must bring it back to its trajectory: end nearer the
// line between the marker's nearest samples around it (within `reach` =
// w + 1 frames; at that line's point for the sample's frame), or the one
// sample beside it at the take's first or last frames, than it started,
// and either take away at least half of its distance from it or end
// within three noise levels of it (six times the median distance of a
// captured sample from the midpoint of its neighbours, half its second
// difference). A "repair" that only trades one wrong value for another,
// off the trajectory still (the neighbours' estimate is poor on a body,
// on a model's virtual points, on a take's junk first frame), moves the
// sample without mending it. The trajectory is the samples that stay as
// captured: a spike whose repair fails stays, and the other spikes of
// its marker are judged again against it, until none fails. (The line
// of two samples, not the spike test's path through their velocities:
// a repaired sample is judged within the noise of that reference, and
// the path's velocities carry more of it.)
bool repair_returns(const DenoiseState& s, std::size_t reach, double noise_level, std::size_t f, std::size_t i,
                    const Eigen::Vector3d& repaired) {
    const std::size_t nf = s.nf, mm = s.mm;
    auto trajectory = [&](std::size_t g) -> const double* {
        const std::uint8_t st = s.state[g * mm + i];
        return (!(st & kSpike) || (st & kBadRepair)) && detail::finite3(s.raw(g, i)) ? s.raw(g, i) : nullptr;
    };
    // The nearest trajectory sample within `reach` frames on the side `step`, or -1.
    auto nearest = [&](int step) -> long {
        for (std::size_t q = 1; q <= reach; ++q) {
            const long g = static_cast<long>(f) + step * static_cast<long>(q);
            if (g < 0 || g >= static_cast<long>(nf)) return -1;
            if (trajectory(static_cast<std::size_t>(g))) return g;
        }
        return -1;
    };
    long before = nearest(-1), after = nearest(+1);
    if (before < 0 && after < 0) return false;
    if (before < 0) before = after;
    if (after < 0) after = before;
    auto at = [&](long g) { return Eigen::Map<const Eigen::Vector3d>(s.raw(static_cast<std::size_t>(g), i)); };
    const double t = after > before
                             ? static_cast<double>(static_cast<long>(f) - before) / static_cast<double>(after - before)
                             : 0.0;
    const Eigen::Vector3d line = (1 - t) * at(before) + t * at(after);
    const double off = (repaired - line).norm(), off_before = (at(static_cast<long>(f)) - line).norm();
    return off < off_before && off <= std::max(0.5 * off_before, kMendedWithinNoiseLevels * noise_level);
}

// Do no harm, for the spikes: kBadRepair on each repaired spike whose
// repair does not return (repair_returns), marker by marker in parallel.
void mark_bad_repairs(DenoiseState& s, double noise_level) {
    const std::size_t nf = s.nf, mm = s.mm;
    const std::size_t reach = static_cast<std::size_t>(std::max(s.filter.k, 2)) + 1;
    std::vector<std::vector<std::size_t>> repaired_spikes(mm);
    for (std::size_t f = 0; f < nf; ++f)
        for (std::size_t i = 0; i < mm; ++i) {
            const std::uint8_t st = s.state[f * mm + i];
            if ((st & kSpike) && (st & kKept) && detail::finite3(s.raw(f, i))) repaired_spikes[i].push_back(f);
        }
#pragma omp parallel for schedule(dynamic) num_threads(s.threads)
    for (std::size_t i = 0; i < mm; ++i) {
        const std::size_t m = static_cast<std::size_t>(s.cols[i]);
        for (bool failed = true; failed;) {
            failed = false;
            for (const std::size_t f : repaired_spikes[i]) {
                std::uint8_t& st = s.state[f * mm + i];
                if (st & kBadRepair) continue;
                const Eigen::Vector3d offset = Eigen::Map<const Eigen::Vector3f>(&s.cur[s.slot(f, i)]).cast<double>();
                if (!repair_returns(s, reach, noise_level, f, i, s.take.at(f, m) + offset)) {
                    st = static_cast<std::uint8_t>(st | kBadRepair);
                    failed = true;
                }
            }
        }
    }
}

// The result, written over the captured data; frames are independent. A
// correction beyond `bound` (kSuspect) and a bad repair leave the sample
// as captured.
void write_back(DenoiseState& s, double bound, DenoiseReport& rep) {
    Take& take = s.take;
    const std::size_t nf = s.nf, nm = s.nm, mm = s.mm;
    std::size_t filtered = 0, unfiltered = 0;
#pragma omp parallel for schedule(static) num_threads(s.threads) reduction(+ : filtered, unfiltered)
    for (std::size_t f = 0; f < nf; ++f)
        for (std::size_t i = 0; i < mm; ++i) {
            const std::size_t m = static_cast<std::size_t>(s.cols[i]);
            if (!take.present(f, m)) continue;
            std::uint8_t& st = s.state[f * mm + i];
            const bool is_spike = st & kSpike;
            if (!(st & kKept)) {
                if (is_spike) {
                    take.at(f, m).setConstant(kNaN);
                    take.flags()[f * nm + m] = 0;
                } else {
                    ++unfiltered;
                }
                continue;
            }
            const Eigen::Vector3d offset = Eigen::Map<const Eigen::Vector3f>(&s.cur[s.slot(f, i)]).cast<double>();
            if (is_spike ? (st & kBadRepair) != 0 : offset.norm() > bound) {
                if (!is_spike) st = static_cast<std::uint8_t>(st | kSuspect);
                continue;
            }
            take.at(f, m) += offset;
            std::uint8_t& fl = take.flags()[f * nm + m];
            fl = static_cast<std::uint8_t>(is_spike ? (kFilled | kFiltered) : (fl | kFiltered));
            ++filtered;
        }
    rep.filtered += filtered;
    rep.unfiltered += unfiltered;
}

// DenoiseReport::largest_correction: per marker, the largest offset
// write_back put on a sample it kept (a corrected sample or a repaired
// spike; not a suspect, nor a spike left missing). Markers in parallel.
void report_largest_corrections(const DenoiseState& s, DenoiseReport& rep) {
    const std::size_t nf = s.nf, mm = s.mm;
#pragma omp parallel for schedule(static) num_threads(s.threads)
    for (std::size_t i = 0; i < mm; ++i) {
        const std::size_t m = static_cast<std::size_t>(s.cols[i]);
        for (std::size_t f = 0; f < nf; ++f) {
            const std::uint8_t st = s.state[f * mm + i];
            if (!(st & kKept) || (st & (kSuspect | kBadRepair)) || !s.take.present(f, m)) continue;
            note_correction(rep, m, f, Eigen::Map<const Eigen::Vector3f>(&s.cur[s.slot(f, i)]).cast<double>().norm());
        }
    }
}

// The samples left as captured, reported as suspects; a spike left as
// captured is a suspect, not a spike.
void report_suspects(const DenoiseState& s, DenoiseReport& rep) {
    const Take& take = s.take;
    const std::size_t nf = s.nf, mm = s.mm;
    for (std::size_t i = 0; i < mm; ++i) {
        const std::string& name = take.names()[static_cast<std::size_t>(s.cols[i])];
        for (std::size_t f = 0; f < nf; ++f) {
            const std::uint8_t st = s.state[f * mm + i];
            if (!(st & (kSuspect | kBadRepair))) continue;
            const double correction = Eigen::Map<const Eigen::Vector3f>(&s.cur[s.slot(f, i)]).cast<double>().norm();
            add_suspect_sample(rep.suspects, name, f, correction,
                               st & kBadRepair ? SuspectKind::kSpikeRepair : SuspectKind::kLargeCorrection);
            ++rep.suspect_samples;
        }
    }
    std::vector<Spike> removed;
    for (Spike& sp : rep.spikes) {
        const std::size_t i = mesh_of_take_column(s.cols, take.marker_index(sp.marker));
        if (s.state[sp.frame * mm + i] & kBadRepair) continue;
        sp.refilled = take.present(sp.frame, take.marker_index(sp.marker));
        removed.push_back(sp);
    }
    rep.spikes.swap(removed);
    rep.spikes_removed = rep.spikes.size();
}

// The write-back. First, do no harm: a correction beyond the bound, and a
// spike repair that would not bring the sample back onto its own
// trajectory, leave the sample as captured (kSuspect, kBadRepair), reported.
void write_result(DenoiseState& s, DenoiseReport& rep) {
    rep.max_correction = s.o.max_correction > 0.0
                                 ? s.o.max_correction
                                 : s.o.max_correction_noise_ratio * std::max(rep.noise_level, rep.noise_correction);
    mark_bad_repairs(s, rep.noise_level);
    write_back(s, rep.max_correction, rep);
    report_largest_corrections(s, rep);
    report_suspects(s, rep);
}

// The whole of denoise, in place (DenoiseState): the settings checked, the
// first estimates, the spike test, the cutoff, the smoothing rounds and
// the write-back.
DenoiseReport denoise_in_place(Take& take, const MarkerMesh* mesh_in, const DenoiseOptions& o,
                               const ProgressFn& progress, bool check) {
    const DenoiseKernel kernel = parse_denoise_kernel(o.kernel);
    if (!(o.half_width_s >= 0.0)) throw std::invalid_argument("half_width_s must be >= 0");
    if (!(o.max_correction >= 0.0))
        throw std::invalid_argument("max_correction must be >= 0 (0: from the noise level; inf: no bound)");
    if (!(o.max_correction_noise_ratio > 0.0)) throw std::invalid_argument("max_correction_noise_ratio must be > 0");
    if (check) check_coordinates(take, "denoise");
    DenoiseReport rep;
    rep.units = take.units();
    rep.kernel = to_string(kernel);
    rep.largest_correction.assign(take.num_markers(), 0.0);
    rep.largest_correction_frame.assign(take.num_markers(), 0);
    const std::size_t nf = take.num_frames();
    rep.half_width_frames = static_cast<int>(std::lround(o.half_width_s * take.rate()));
    const int k = rep.half_width_frames;
    rep.cutoff_hz = o.cutoff_hz > 0.0 ? o.cutoff_hz : 0.443 * take.rate() / (2.0 * k + 1.0);
    const bool butter = kernel == DenoiseKernel::kButterworth || kernel == DenoiseKernel::kButterworthGlobal;
    if (!butter) rep.cutoff_hz = 0.443 * take.rate() / (2.0 * k + 1.0);
    if (nf == 0 || (k == 0 && !butter)) return rep;
    // Bad filter settings throw here, before any parallel region.
    if (butter) check_butterworth(take.rate(), rep.cutoff_hz, o.butterworth_order);
    TemporalFilter filter{
            kernel,
            butter,
            k,
            o.savgol_order,
            nf,
            butter ? butterworth_sections(take.rate(), rep.cutoff_hz, o.butterworth_order) : std::vector<Biquad>{}};
    if (kernel == DenoiseKernel::kButterworthGlobal) {
        denoise_globally(take, filter, rep);
        return rep;
    }
    if (o.iterations < 1) throw std::invalid_argument("iterations must be at least 1");
    std::optional<MarkerMesh> own;
    if (!mesh_in) own = MarkerMesh::from_take(take);
    DenoiseState s(take, o, mesh_in ? *mesh_in : *own, std::move(filter));
    clear_positions(s);
    fit_head_rotations(s);
    // With the spike test and the target in the frames, the first rounds'
    // estimates come with the spike test's, into cur (where no frame reads
    // them until the spikes are judged); only the frames with a spike are
    // computed again.
    const bool both = o.reject_spikes && o.target_in_frames;
    compute_all(s, nullptr,
                both                                     ? Fits::kBoth
                : o.target_in_frames && !o.reject_spikes ? Fits::kInFrames
                                                         : Fits::kLeaveOut);
    // Measured before the spike test, which judges trajectories against it
    // (the take is still as captured until the result is written).
    rep.noise_level = measure_noise_level(take, s.cols);
    if (o.reject_spikes) reject_spikes(s, both, rep);
    choose_cutoff_from_d_noise(s, rep);
    smoothing_rounds(s, rep, progress);
    write_result(s, rep);
    return rep;
}

// denoise in the memory of `take`, with the scan of the coordinates where `check`.
DenoiseResult denoise_moved(Take&& take, const MarkerMesh* mesh, const DenoiseOptions& options,
                            const ProgressFn& progress, bool check) {
    DenoiseResult result{std::move(take), {}};
    result.report = denoise_in_place(result.take, mesh, options, progress, check);
    return result;
}

}  // namespace

DenoiseResult denoise(Take&& take, const MarkerMesh* mesh, const DenoiseOptions& options, const ProgressFn& progress) {
    return denoise_moved(std::move(take), mesh, options, progress, true);
}

DenoiseResult detail::denoise_unchecked(Take&& take, const MarkerMesh* mesh, const DenoiseOptions& options,
                                        const ProgressFn& progress) {
    return denoise_moved(std::move(take), mesh, options, progress, false);
}

DenoiseResult denoise(const Take& take, const MarkerMesh* mesh, const DenoiseOptions& options,
                      const ProgressFn& progress) {
    return denoise(Take(take), mesh, options, progress);
}

}  // namespace facecap_pcl
