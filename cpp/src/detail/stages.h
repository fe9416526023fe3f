// SPDX-License-Identifier: MIT
// facecap_pcl (private): the cleaning stages for clean(), which checks the
// coordinates of its input once. Every sample a later stage sees comes from
// that input (a fragment's, a fill's or a smoothing's), so each stage's own
// scan of the whole take (a pass over its memory) is left out; the options
// are still checked.
#pragma once

#include "facecap_pcl/denoising.h"
#include "facecap_pcl/gap_filling.h"
#include "facecap_pcl/labeling.h"

namespace facecap_pcl {
namespace detail {

LabelResult label_unchecked(const Take& take, const MarkerMesh* mesh, const LabelOptions& options,
                            const ProgressFn& progress);
GapFillResult fill_gaps_unchecked(Take&& take, const MarkerMesh* mesh, const GapFillOptions& options,
                                  const ProgressFn& progress);
DenoiseResult denoise_unchecked(Take&& take, const MarkerMesh* mesh, const DenoiseOptions& options,
                                const ProgressFn& progress);

}  // namespace detail
}  // namespace facecap_pcl
