// SPDX-License-Identifier: MIT
// facecap_pcl: a marker's local deformation carried across a gap from its ends (labeling and gap filling).
#pragma once

#include <Eigen/Core>
#include <cstddef>

namespace facecap_pcl {
namespace detail {

// The local deformation d of a marker over a gap, from its samples just
// before and after it (the gap-filling blend, Park 2010 §4.3): d0 measured at
// frame f0 and d1 at f1 (-1: not measured there). Interpolated linearly in
// time between the two, constant from the one an edge gap has, zero with
// neither.
struct CarriedOffset {
    Eigen::Vector3d d0 = Eigen::Vector3d::Zero(), d1 = Eigen::Vector3d::Zero();
    long f0 = -1, f1 = -1;

    Eigen::Vector3d at(std::size_t f) const {
        if (f0 >= 0 && f1 >= 0) {
            const double t = static_cast<double>(static_cast<long>(f) - f0) / static_cast<double>(f1 - f0);
            return (1.0 - t) * d0 + t * d1;
        }
        if (f0 >= 0) return d0;
        if (f1 >= 0) return d1;
        return Eigen::Vector3d::Zero();
    }
};

}  // namespace detail
}  // namespace facecap_pcl
