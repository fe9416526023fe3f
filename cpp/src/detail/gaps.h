// SPDX-License-Identifier: MIT
// facecap_pcl (private): gaps from a mask of present samples.
#pragma once

#include <cstdint>
#include <vector>

#include "facecap_pcl/take.h"

namespace facecap_pcl {
namespace detail {

/// find_gaps(take) for the take whose sample (f, m) is present where
/// present[f * markers + m] is nonzero: a scan of one byte per sample.
std::vector<Gap> find_gaps(const std::uint8_t* present, std::size_t frames, std::size_t markers);

}  // namespace detail
}  // namespace facecap_pcl
