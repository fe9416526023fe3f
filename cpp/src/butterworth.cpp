// SPDX-License-Identifier: MIT
// facecap_pcl: the Butterworth low-pass's sections and settings check, and butterworth_filtfilt.
#include <cmath>
#include <stdexcept>
#include <string>

#include "detail/butterworth.h"
#include "facecap_pcl/denoising.h"

namespace facecap_pcl {
namespace detail {

std::vector<Biquad> butterworth_sections(double rate, double cutoff, int order) {
    std::vector<Biquad> sos;
    const double w0 = 2.0 * M_PI * cutoff / rate;
    const double cw = std::cos(w0), sw = std::sin(w0);
    for (int k = 0; k < order / 2; ++k) {
        const double q = 1.0 / (2.0 * std::cos(M_PI * (2.0 * k + 1.0) / (2.0 * order)));
        const double alpha = sw / (2.0 * q), a0 = 1.0 + alpha;
        sos.push_back(
                {(1.0 - cw) / 2.0 / a0, (1.0 - cw) / a0, (1.0 - cw) / 2.0 / a0, -2.0 * cw / a0, (1.0 - alpha) / a0});
    }
    return sos;
}

void check_butterworth(double rate, double cutoff_hz, int order) {
    if (!(cutoff_hz > 0.0) || !(cutoff_hz < rate / 2.0))
        throw std::invalid_argument("butterworth cutoff must lie in (0, rate/2) = (0, " + std::to_string(rate / 2.0) +
                                    ") Hz, got " + std::to_string(cutoff_hz));
    if (order < 2 || order > 8 || order % 2 != 0)
        throw std::invalid_argument("butterworth order must be 2, 4, 6 or 8, got " + std::to_string(order));
}

}  // namespace detail

std::vector<double> butterworth_filtfilt(const std::vector<double>& x, double rate, double cutoff_hz, int order) {
    detail::check_butterworth(rate, cutoff_hz, order);
    std::vector<double> y(x.size()), work;
    const double* const in[1] = {x.data()};
    double* const out[1] = {y.data()};
    detail::filtfilt_runs<1>(detail::butterworth_sections(rate, cutoff_hz, order), in, x.size(), out, work);
    return y;
}

}  // namespace facecap_pcl
