// SPDX-License-Identifier: MIT
// facecap_pcl (private): rotation fits in batches.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>

namespace facecap_pcl {
namespace detail {

/// The rotation fits of n cross-covariances h[k] (sum of reference offset
/// times current offset^T, as fit_rotation takes), each from the bound
/// bound[k] that suits QCP ((sum |a|^2 + sum |b|^2) / 2; 0: none). r[k] and
/// ok[k] are what fit_rotation's QCP gives for h[k] and bound[k], bit for
/// bit; four fits run side by side, in AVX2 registers where the processor
/// has them (chosen at run time).
void fit_rotations(std::size_t n, const Eigen::Matrix3d* h, const double* bound, Eigen::Matrix3d* r,
                   std::uint8_t* ok);

}  // namespace detail
}  // namespace facecap_pcl
