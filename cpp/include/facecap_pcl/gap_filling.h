// SPDX-License-Identifier: MIT
// facecap_pcl: hole filling (Park 2010 §4.3) and simple temporal baselines.
#pragma once

#include <string>
#include <vector>

#include "facecap_pcl/marker_mesh.h"
#include "facecap_pcl/progress.h"
#include "facecap_pcl/take.h"

namespace facecap_pcl {

/// Options for fill_gaps.
struct GapFillOptions {
    /// "local" (default, ours): per gap, the neutral-reference local estimate
    /// (fit frames, residual-weighted neighbors), PCA on local coordinates,
    /// PCA of the whole marker set (in the head's frame and plain), the
    /// rigid carry of the neighbors from the gap ends, the cubic
    /// interpolation between them, the pattern fill from the marker of
    /// steadiest offset and the rigid carry of the markers most rigidly
    /// attached to it (wherever the mesh puts them), combined with the
    /// weights of least mean squared error on gaps of the same length (at
    /// most 2 s) simulated in the captured data on each side of the real
    /// one (how far the estimators' co-variation is trusted is chosen by
    /// predicting one side from the other), plus the local deformation
    /// blended from the gap ends.
    /// Ablations: "local_neutral" (the neutral estimate + blending alone),
    /// "pca_global" (head-frame global PCA alone).
    /// Baselines: "park2010" (the paper's Eq. 3 as written: Lipman frames,
    /// consistent reference subsets, no blending); "pca_ph2006" (Park &
    /// Hodgins 2006 PCA on local coordinates, our reconstruction);
    /// "pattern" (Vicon pattern fill from the best-correlated donor);
    /// "rigid" (Vicon/QTM rigid-body fill from 3+ neighbors);
    /// "gloersen2016" (Gløersen & Federolf 2016 weighted PCA, R2);
    /// "linear" / "spline" (cubic Hermite): per-marker interpolation in time.
    std::string method = "local";
    /// "" picks the method's own ("fit" for local, "lipman" for park2010).
    std::string frame_method;
    /// "" picks the method's own ("residual" for local, "uniform" for
    /// park2010); see NeighborWeighting.
    std::string weighting;
    /// Gaps longer than this many frames stay missing (0: no limit).
    int max_gap_frames = 0;
    /// The same limit in seconds (0: no limit); the stricter one applies.
    double max_gap_s = 0.0;
    /// An edge gap (before a marker's first sample or after its last) is
    /// extrapolated only up to this many seconds; a longer one stays missing
    /// and is reported (0: no limit).
    double max_edge_gap_s = 0.5;
    /// A marker is estimated only from at least this many present neighbors.
    int min_neighbors = 2;
    /// "local": the deformation d at each gap end is the mean over up to this
    /// many seconds of captured samples next to the gap, so that the noise of
    /// one sample is not carried across the whole gap.
    double blend_window_s = 0.05;
    /// Threads for the neighbor-based methods (OpenMP, across gaps and
    /// frames); 0: as many as the machine has. The result does not depend
    /// on it.
    int threads = 0;
};

/// A gap that stayed (partly) missing, and why.
struct UnfilledGap {
    std::string marker;
    std::size_t first = 0;   ///< first missing frame (0-based)
    std::size_t length = 0;  ///< frames still missing in this run
    std::string reason;      ///< "longer than max_gap", "no usable neighbors", ...
};

/// A gap that was filled (fully or partly), with the fill's own estimate of
/// how wrong it is.
struct FilledGap {
    std::string marker;
    std::size_t first = 0;   ///< first missing frame (0-based)
    std::size_t length = 0;  ///< frames of the gap (filled or not)
    /// The predicted RMS 3-D error per filled sample (take units), from the
    /// error moments of the gaps "local" simulates beside this one to weigh
    /// its estimators; NaN for the methods without that calibration.
    double expected_error = 0.0;
    /// A calibrated 90% upper bound on the actual RMS error (take units): on
    /// held-out random gaps, about 9 in 10 stay under it. NaN as above.
    double error_bound90 = 0.0;
    /// The estimators that got weight (> 0) and their weights (summing to 1);
    /// {method} and {1} for a method without a calibration.
    std::vector<std::string> estimators;
    std::vector<double> weights;
};

struct GapFillReport {
    std::string method;
    std::string units;              ///< the take's units, those of every length here
    std::size_t filled = 0;         ///< samples filled
    std::size_t still_missing = 0;  ///< samples still missing
    std::vector<UnfilledGap> unfilled;
    std::vector<std::size_t> filled_per_marker;  ///< in take order
    /// Samples filled (by the neighbor-based methods) with fewer than
    /// min_neighbors of the marker's neighbors captured at that frame: they
    /// rest on neighbors that were filled themselves, and their error can
    /// grow along such chains without bound. Bound them with max_gap_s.
    std::size_t from_fills = 0;
    std::vector<std::size_t> from_fills_per_marker;  ///< in take order
    std::vector<FilledGap> gaps;  ///< every gap (partly) filled, in marker (take order), then frame order
};

struct GapFillResult {
    Take take;
    GapFillReport report;
};

/// The gap-fill methods; GapFillOptions::method names one (see there).
enum class FillMethod {
    kLocal,         ///< "local", the default
    kLocalNeutral,  ///< "local_neutral"
    kPark2010,      ///< "park2010"
    kPcaPh2006,     ///< "pca_ph2006"
    kPcaGlobal,     ///< "pca_global"
    kPattern,       ///< "pattern"
    kRigid,         ///< "rigid"
    kGloersen2016,  ///< "gloersen2016"
    kLinear,        ///< "linear"
    kSpline,        ///< "spline"
};

/// The names GapFillOptions::method accepts, in FillMethod's order (the
/// default, "local", first).
const std::vector<std::string>& fill_method_names();
/// The method named `name`. \throws std::invalid_argument naming them all.
FillMethod parse_fill_method(const std::string& name);
std::string to_string(FillMethod method);

/// Fills missing samples. Filled samples get the kFilled flag; nothing is
/// invented for a marker without usable neighbors (it is reported instead).
/// `mesh` may be null for "linear"/"spline", and for the others then is
/// built from the take's first complete frame.
/// \throws std::invalid_argument for an unknown method or a mesh naming a
///         marker the take lacks.
GapFillResult fill_gaps(const Take& take, const MarkerMesh* mesh, const GapFillOptions& options = {},
                        const ProgressFn& progress = {});

/// The same, filling `take` itself where the method allows (the
/// neighbor-based ones: local, local_neutral, park2010, pca_ph2006 and
/// pca_global), without the copy: for long takes the caller no longer needs.
/// The result is the same as the copying overload's, bit for bit.
GapFillResult fill_gaps(Take&& take, const MarkerMesh* mesh, const GapFillOptions& options = {},
                        const ProgressFn& progress = {});

}  // namespace facecap_pcl
