// SPDX-License-Identifier: MIT
// facecap_pcl: the whole cleaning pipeline, label -> fill -> denoise.
#pragma once

#include <optional>

#include "facecap_pcl/denoising.h"
#include "facecap_pcl/gap_filling.h"
#include "facecap_pcl/labeling.h"
#include "facecap_pcl/marker_mesh.h"
#include "facecap_pcl/take.h"

namespace facecap_pcl {

struct CleanOptions {
    bool label = true;
    bool fill = true;
    bool denoise = true;
    LabelOptions label_options;
    GapFillOptions fill_options;
    DenoiseOptions denoise_options;
    MarkerMeshOptions mesh_options;  ///< when the mesh is built from the take
    /// The frame of the reference pose when the mesh is built from the take;
    /// unset: the first frame with every marker that can be placed, or the
    /// robust pose of many frames (reference_pose).
    std::optional<std::size_t> reference_frame;
    /// Drop the markers the mesh leaves out (never present, or too rarely to
    /// be placed) from the output; false: they stay in it as they are.
    bool drop_unseen = false;
    /// Threads for the stages that run in parallel (gap filling and
    /// denoising); > 0 overrides fill_options.threads and
    /// denoise_options.threads. The result does not depend on it.
    int threads = 0;

    /// A preset for previews of long takes, 2 to 6 times less CPU time than
    /// the defaults and measurably less accurate (docs/performance.md has
    /// both on the same takes): the fill's one neutral-reference estimate
    /// ("local_neutral") instead of the six-estimator hybrid, one smoothing
    /// round instead of five, and neither the labeling's swap check nor the
    /// denoiser's spike test. Unlabeled fragments are still re-attached.
    static CleanOptions fast();
};

struct CleanReport {
    std::string units;                                       ///< the take's units, those of every length in the report
    bool labeled = false, filled = false, denoised = false;  ///< which stages ran
    /// The take's markers the marker mesh leaves out (never present, or too
    /// rarely to be placed): the stages leave them as they are.
    std::vector<LeftOutMarker> left_out;
    /// One line each: what the reader found unusual (Take::warnings) and
    /// what the clean found doubtful about its input, such as a marker set
    /// that does not look like a face.
    std::vector<std::string> warnings;
    LabelReport label;
    GapFillReport fill;
    DenoiseReport denoise;
    std::size_t frames = 0, markers = 0;
    std::size_t missing_before = 0, missing_after = 0;
};

struct CleanResult {
    Take take;
    MarkerMesh mesh;  ///< the mesh used (built from the take if none was given)
    CleanReport report;
};

/// A warning when the marker mesh does not look like one over a face (mean
/// edge length, extent or marker count far from any face marker set), or "".
std::string face_likeness_warning(const MarkerMesh& mesh, const std::string& units);

/// Labels fragments, fills gaps, then denoises (each stage can be turned
/// off). Every stage sees the previous one's output; flags record what each
/// sample went through.
CleanResult clean(const Take& take, const MarkerMesh* mesh = nullptr, const CleanOptions& options = {},
                  const ProgressFn& progress = {});

}  // namespace facecap_pcl
