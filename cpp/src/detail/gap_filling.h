// SPDX-License-Identifier: MIT
// facecap_pcl (private): the gap fill's entry point for clean().
#pragma once

#include "facecap_pcl/gap_filling.h"

namespace facecap_pcl {
namespace detail {

/// fill_gaps() without its scan of the take's coordinates, which clean() has
/// checked once for every stage (pipeline.cpp); the options are still checked.
GapFillResult fill_gaps_unchecked(Take&& take, const MarkerMesh* mesh, const GapFillOptions& options,
                                  const ProgressFn& progress);

}  // namespace detail
}  // namespace facecap_pcl
