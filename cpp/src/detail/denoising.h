// SPDX-License-Identifier: MIT
// facecap_pcl (private): the denoiser's entry point for clean().
#pragma once

#include "facecap_pcl/denoising.h"

namespace facecap_pcl {
namespace detail {

/// denoise() without its scan of the take's coordinates, which clean() has
/// checked once for every stage (pipeline.cpp); the options are still checked.
DenoiseResult denoise_unchecked(Take&& take, const MarkerMesh* mesh, const DenoiseOptions& options,
                                const ProgressFn& progress);

}  // namespace detail
}  // namespace facecap_pcl
