// SPDX-License-Identifier: MIT
// facecap_pcl (private): the per-point weights of the weighted fits, checked.
#pragma once

#include <Eigen/Core>
#include <stdexcept>

namespace facecap_pcl {
namespace detail {

/// `w` (#N, or empty for all ones), checked.
/// \throws std::invalid_argument for another size, a negative weight or a
///         total that is not positive.
inline Eigen::VectorXd normalized_weights(const Eigen::VectorXd& w, Eigen::Index n) {
    if (w.size() == 0) return Eigen::VectorXd::Ones(n);
    if (w.size() != n) throw std::invalid_argument("weights must have one entry per point");
    if (!(w.minCoeff() >= 0.0) || !(w.sum() > 0.0))
        throw std::invalid_argument("weights must be non-negative with a positive sum");
    return w;
}

}  // namespace detail
}  // namespace facecap_pcl
