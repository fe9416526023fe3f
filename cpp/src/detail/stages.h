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
// label() with rounds that search every probe and judge every pair again,
// as if they kept nothing from the rounds before: the same outcome (a round
// keeps only what the joins since cannot have changed), at a cost that
// grows with the square of the take's length. For the tests that check it.
LabelResult label_redoing_rounds(const Take& take, const MarkerMesh* mesh, const LabelOptions& options);
GapFillResult fill_gaps_unchecked(Take&& take, const MarkerMesh* mesh, const GapFillOptions& options,
                                  const ProgressFn& progress);
DenoiseResult denoise_unchecked(Take&& take, const MarkerMesh* mesh, const DenoiseOptions& options,
                                const ProgressFn& progress);

}  // namespace detail
}  // namespace facecap_pcl
