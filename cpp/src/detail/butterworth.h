// SPDX-License-Identifier: MIT
// facecap_pcl (private): the zero-phase Butterworth low-pass, biquad sections run forward and backward.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <vector>

namespace facecap_pcl {
namespace detail {

struct Biquad {
    double b0, b1, b2, a1, a2;
};

// Butterworth low-pass as cascaded biquads (bilinear transform with
// pre-warping; the same poles as scipy.signal.butter).
std::vector<Biquad> butterworth_sections(double rate, double cutoff, int order);

// Throws std::invalid_argument unless cutoff_hz lies in (0, rate / 2) and
// order is 2, 4, 6 or 8.
void check_butterworth(double rate, double cutoff_hz, int order);

// One pass of the cascade over L series interleaved in x (x[L t + c]:
// series c at t, t < n), in place, forward or backward (the backward pass
// is the forward pass of the reversed series), each section started in its
// steady state for a constant input at the pass's first sample (scipy's
// sosfilt_zi times that sample). The series are independent: with L > 1,
// L recurrences are in flight instead of one, each with the same arithmetic.
template <int L>
void sos_pass(const std::vector<Biquad>& sos, double* x, std::size_t n, bool backward) {
    if (n == 0) return;
    const std::ptrdiff_t step = backward ? -L : L;
    double* const first = backward ? x + L * (n - 1) : x;
    for (const Biquad& s : sos) {
        // Transposed direct form II; low-pass DC gain is 1, so y = x0 at rest.
        double z1[L], z2[L];
        for (int c = 0; c < L; ++c) {
            z2[c] = (s.b2 - s.a2) * first[c];
            z1[c] = (s.b1 - s.a1) * first[c] + z2[c];
        }
        double* v = first;
        for (std::size_t q = 0; q < n; ++q, v += step)
            for (int c = 0; c < L; ++c) {
                const double in = v[c], y = s.b0 * in + z1[c];
                z1[c] = s.b1 * in - s.a1 * y + z2[c];
                z2[c] = s.b2 * in - s.a2 * y;
                v[c] = y;
            }
    }
}

// Zero-phase filtering of L runs of finite values x[c][0, n), n >= 2, into
// y[c] (which may be x[c]), filtered side by side. work: scratch, resized
// as needed.
template <int L>
void filtfilt_run(const std::vector<Biquad>& sos, const double* const (&x)[L], std::size_t n, double* const (&y)[L],
                  std::vector<double>& work) {
    // scipy's default padlen for sosfiltfilt: 3 * (2 * sections + 1), with
    // odd extension at both ends.
    const std::size_t pad = std::min<std::size_t>(3 * (2 * sos.size() + 1), n - 1), total = n + 2 * pad;
    work.resize(L * total);
    double* e = work.data();
    for (int c = 0; c < L; ++c) {
        const double* r = x[c];
        for (std::size_t t = 0; t < pad; ++t) {
            e[L * t + c] = 2.0 * r[0] - r[pad - t];
            e[L * (pad + n + t) + c] = 2.0 * r[n - 1] - r[n - 2 - t];
        }
        for (std::size_t t = 0; t < n; ++t) e[L * (pad + t) + c] = r[t];
    }
    sos_pass<L>(sos, e, total, false);
    sos_pass<L>(sos, e, total, true);
    for (int c = 0; c < L; ++c)
        for (std::size_t t = 0; t < n; ++t) y[c][t] = e[L * (pad + t) + c];
}

// filtfilt over each run of finite values of L series x[c][0, n), into y[c]
// (which may be x[c]); a run of one value is kept, and NaN stays NaN. The
// series must be finite at the same samples (the axes of one marker's d):
// the runs are x[0]'s. Filtered together, they come out the same bit for
// bit as one by one.
template <int L>
void filtfilt_runs(const std::vector<Biquad>& sos, const double* const (&x)[L], std::size_t n, double* const (&y)[L],
                   std::vector<double>& work) {
    std::size_t i = 0;
    while (i < n) {
        if (!std::isfinite(x[0][i])) {
            for (int c = 0; c < L; ++c) y[c][i] = std::numeric_limits<double>::quiet_NaN();
            ++i;
            continue;
        }
        std::size_t j = i;
        while (j < n && std::isfinite(x[0][j])) ++j;
        if (j - i >= 2) {
            const double* xr[L];
            double* yr[L];
            for (int c = 0; c < L; ++c) xr[c] = x[c] + i, yr[c] = y[c] + i;
            filtfilt_run<L>(sos, xr, j - i, yr, work);
        } else {
            for (int c = 0; c < L; ++c) y[c][i] = x[c][i];
        }
        i = j;
    }
}

}  // namespace detail
}  // namespace facecap_pcl
