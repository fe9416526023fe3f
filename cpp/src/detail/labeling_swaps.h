// SPDX-License-Identifier: MIT
// facecap_pcl (private): the labeler's swap check, which undoes label swaps between labeled markers.
#pragma once

#include <cstddef>
#include <vector>

#include "facecap_pcl/labeling.h"
#include "facecap_pcl/local_coords.h"
#include "facecap_pcl/marker_mesh.h"
#include "facecap_pcl/take.h"

namespace facecap_pcl {
namespace detail {

/// Undoes swaps in `take`, in place: at a frame where markers i and k both
/// sit farther than `thr` from their neighbor estimates but each sits near
/// the other's, exchanges them; a run of such frames stays undone where that
/// mends the trajectories around it. `cols`: the take column of each mesh
/// marker. `stride` is LabelOptions::swap_check_stride; *checked gets the
/// number of frames checked. Returns the runs undone.
std::vector<SwapFix> fix_swaps(Take& take, const MarkerMesh& mesh, const std::vector<int>& cols,
                               const LocalPredictor& pred, double thr, int min_neighbors, int stride, int threads,
                               std::size_t* checked);

}  // namespace detail
}  // namespace facecap_pcl
