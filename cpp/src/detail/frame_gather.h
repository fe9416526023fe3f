// SPDX-License-Identifier: MIT
// facecap_pcl (private): a take's frame in mesh order, and whether a position in it is present.
#pragma once

#include <cmath>
#include <cstddef>
#include <vector>

#include "facecap_pcl/take.h"

namespace facecap_pcl {
namespace detail {

/// True when all three coordinates are finite.
inline bool finite3(const double* p) { return std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]); }

/// Copies frame f of `take` into #M by 3 mesh order (`out` is resized).
void gather_frame(const Take& take, const std::vector<int>& columns, std::size_t f, std::vector<double>& out);
/// The same into `out`, which holds #M x 3 values.
void gather_frame(const Take& take, const std::vector<int>& columns, std::size_t f, double* out);

}  // namespace detail
}  // namespace facecap_pcl
