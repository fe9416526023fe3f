// SPDX-License-Identifier: MIT
// facecap_pcl (private): the labeling's entry points for clean() and for the tests of its rounds.
#pragma once

#include "facecap_pcl/labeling.h"

namespace facecap_pcl {
namespace detail {

/// label() without its scan of the take's coordinates, which clean() has
/// checked once for every stage (pipeline.cpp); the options are still checked.
LabelResult label_unchecked(const Take& take, const MarkerMesh* mesh, const LabelOptions& options,
                            const ProgressFn& progress);
/// label() with rounds that search every probe and judge every pair again,
/// as if they kept nothing from the rounds before: the same outcome (a round
/// keeps only what the joins since cannot have changed), at a cost that
/// grows with the square of the take's length. For the tests that check it.
LabelResult label_redoing_rounds(const Take& take, const MarkerMesh* mesh, const LabelOptions& options);

}  // namespace detail
}  // namespace facecap_pcl
