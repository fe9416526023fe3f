// SPDX-License-Identifier: MIT
// facecap_pcl: noise removal in local coordinates (Park 2010 §4.4, Eqs. 4-6).
#pragma once

#include <string>
#include <vector>

#include "facecap_pcl/marker_mesh.h"
#include "facecap_pcl/progress.h"
#include "facecap_pcl/take.h"

namespace facecap_pcl {

/// How the butterworth kernel's cutoff is chosen where cutoff_hz is 0.
enum class CutoffChoice {
    /// The cutoff with the least expected error for the take's own noise:
    /// Stein's unbiased risk estimate of the filtered d, with the noise of d
    /// measured from its second differences (DenoiseReport::d_noise), over
    /// the candidates from 0.5 Hz to 0.45 * rate and no filter at all. A
    /// clean take is hardly filtered, if at all (its real motion stays), a
    /// noisy one more.
    kFromNoise,
    /// The -3 dB cutoff of the mean window, 0.443 * rate / (2k + 1), so that
    /// the kernels compare at one cutoff.
    kMeanWindow,
};

/// How denoise smooths the local deformation over time; DenoiseOptions::kernel
/// names one (see there).
enum class DenoiseKernel {
    kButterworth,        ///< "butterworth", the default
    kMean,               ///< "mean"
    kGaussian,           ///< "gaussian"
    kSavgol,             ///< "savgol"
    kButterworthGlobal,  ///< "butterworth_global"
};

/// The names DenoiseOptions::kernel accepts, in DenoiseKernel's order.
const std::vector<std::string>& denoise_kernel_names();
/// The kernel named `name`. \throws std::invalid_argument naming them all.
DenoiseKernel parse_denoise_kernel(const std::string& name);
std::string to_string(DenoiseKernel kernel);

/// Options for denoise.
struct DenoiseOptions {
    /// How the local deformation d = p - p^ (Eq. 4) is smoothed over time:
    /// "butterworth" (default: zero-phase low-pass on d, the best measured,
    /// docs/cleaning.md), "mean" (the paper's Eq. 5), "gaussian", "savgol"
    /// (local polynomial); or "butterworth_global", the zero-phase low-pass
    /// of the global positions that the paper argues against.
    std::string kernel = "butterworth";
    /// Half-width of the mean / gaussian / savgol window in seconds (the
    /// paper's k = 5 frames at 120 Hz). Gaussian: sigma = half-width / 2.
    double half_width_s = 5.0 / 120.0;
    /// Cutoff of the butterworth kernels in Hz; 0: chosen by cutoff_choice
    /// ("butterworth_global" always takes the mean window's).
    double cutoff_hz = 0.0;
    CutoffChoice cutoff_choice = CutoffChoice::kFromNoise;
    int butterworth_order = 2;  ///< even, 2..8
    int savgol_order = 2;       ///< polynomial degree of "savgol"
    /// Rounds of p <- p^(p) + S(p_captured - p^(p)): the neighbors' estimate
    /// p^ comes from the previous round's denoised positions, while d is
    /// always measured against the captured data, so nothing is smoothed
    /// twice. 1 is the paper's Eq. 6 exactly; more rounds also remove the
    /// neighbors' own noise from the estimate. Rounds stop early (keeping the
    /// last good one) when an update grows instead of shrinking.
    int iterations = 5;
    std::string frame_method = "fit";
    /// Uniform weights average the neighbors' noise best (measured); the
    /// residual weights that help gap filling concentrate it.
    std::string weighting = "uniform";
    int min_neighbors = 2;
    /// In the smoothing rounds, fit each neighbor's rotation with the marker
    /// being estimated among its neighbors (as the paper's frames do; the
    /// centroids still leave it out): one rotation fit per marker and frame
    /// instead of one per mesh edge, and measured more accurate on the
    /// AnimFace takes (docs/cleaning.md). false: every fit leaves the marker
    /// out. Spikes are always judged with fits that leave it out.
    bool target_in_frames = true;
    /// Spike rejection: a sample whose d jumps from its temporal median by
    /// more than spike_z robust standard deviations (per coordinate, from the
    /// median of the 3-D jump, which is 1.54 sigma for Gaussian noise), and by more than
    /// spike_min x the mean edge length, is treated as missing and refilled
    /// from its neighbors and the smoothed d.
    /// A spike is a short excursion that comes back: a suspect is taken out
    /// only when its run of frames has captured samples on both sides, d
    /// over the run leaves the line between d on either side by more than
    /// d steps across the run (a change of level never does, however fast),
    /// and the marker's own trajectory leaves its smooth motion between those
    /// samples (the cubic through them at the velocities the trajectory has
    /// there) by more than half the limit. A sustained change (an eyelid closing, at
    /// the take's first or last frames too) is not a spike; at those frames
    /// a run is one only where both d and the marker's trajectory jump
    /// beyond the limit from the one side there is (a wild sample). A
    /// spike's repair must mend it: take away at least half of its distance
    /// from the line between the marker's nearest samples that stay as
    /// captured (the one beside it at the take's ends), or end within three
    /// noise levels of it; one that would not is left as captured and
    /// reported as a suspect, and its marker's other repairs are judged
    /// again with it as part of the trajectory.
    bool reject_spikes = true;
    double spike_z = 5.0;
    double spike_min = 0.12;
    /// No captured sample is moved by more than this (take units) by the
    /// smoothing; a sample whose correction would be larger is left as
    /// captured and reported as a suspect. 0: max_correction_noise_ratio
    /// times the larger of the measured noise level
    /// (DenoiseReport::noise_level) and the correction that removing the
    /// measured noise of d takes (DenoiseReport::noise_correction): a clean
    /// take changes by less than its own noise, and a noisy one loses its
    /// noise, however large; infinity: no bound. Spikes are not bound by it
    /// (their repair is checked against the marker's own trajectory instead).
    double max_correction = 0.0;
    double max_correction_noise_ratio = 1.0;
    /// Threads (OpenMP, across frames and markers); 0: as many as the machine
    /// has. The result does not depend on it.
    int threads = 0;
};

struct Spike {
    std::string marker;
    std::size_t frame = 0;
    double size = 0.0;      ///< |d - median d| in take units
    bool refilled = false;  ///< false: no estimate was possible, left missing
};

/// Why a run of samples was left as captured.
enum class SuspectKind {
    kLargeCorrection,  ///< the smoothing would move it by more than max_correction
    kSpikeRepair,      ///< a spike whose repair would take it farther from its trajectory
};

/// A run of one marker's captured samples that the denoiser doubts but left
/// as they are.
struct Suspect {
    std::string marker;
    std::size_t first = 0;   ///< first frame (0-based)
    std::size_t length = 0;  ///< frames in the run
    double largest = 0.0;    ///< the largest correction it would have made (take units)
    SuspectKind kind = SuspectKind::kLargeCorrection;
};

struct DenoiseReport {
    std::string units;  ///< the take's units, those of every length here
    std::string kernel;
    int half_width_frames = 0;
    int iterations = 0;  ///< rounds actually used (see DenoiseOptions::iterations)
    /// The cutoff used (butterworth kernels); 0 where CutoffChoice::kFromNoise
    /// found that no filter lowers the expected error of d (a clean take: d
    /// is left as it is, but for its spikes).
    double cutoff_hz = 0.0;
    /// The noise of the first round's d per coordinate (take units), from
    /// its median 3-D second difference: it chooses the cutoff
    /// (CutoffChoice::kFromNoise) and sets noise_correction.
    double d_noise = 0.0;
    std::size_t filtered = 0;    ///< samples changed by the filter
    std::size_t unfiltered = 0;  ///< present samples with no usable neighbors (kept)
    std::size_t spikes_removed = 0;
    std::vector<Spike> spikes;
    /// The take's noise level: the median, over its captured samples, of
    /// the 3-D second difference |p(f-1) - 2 p(f) + p(f+1)| (take units).
    double noise_level = 0.0;
    /// The largest correction that removing noise of d_noise makes with
    /// this filter, 5.54 standard deviations of it (a 3-D norm Gaussian
    /// noise exceeds once in a million samples), take units.
    double noise_correction = 0.0;
    double max_correction = 0.0;      ///< the bound that was applied (take units)
    std::size_t suspect_samples = 0;  ///< samples left as captured (all suspects)
    std::vector<Suspect> suspects;    ///< in marker, then frame order
    /// Per marker (take order): the largest |denoised - captured| over its
    /// captured samples (take units; a repaired spike counts, a sample left
    /// as captured or removed does not), and the frame of it (0 where no
    /// sample moved, or when the take has no frames).
    std::vector<double> largest_correction;
    std::vector<std::size_t> largest_correction_frame;
};

struct DenoiseResult {
    Take take;
    DenoiseReport report;
};

/// Smooths the local deformation over time and puts it back on the
/// neighbor estimate (Eq. 6), so that rigid motion keeps the face's shape.
/// Missing samples stay missing; windows never spread NaN. `mesh` may be
/// null (built from the take) and is unused by "butterworth_global".
/// \throws std::invalid_argument for an unknown kernel or bad parameters.
DenoiseResult denoise(const Take& take, const MarkerMesh* mesh, const DenoiseOptions& options = {},
                      const ProgressFn& progress = {});
/// The same, working in the memory of `take` (moved in): for long takes, it
/// saves a copy. Its working memory is about two more takes' positions.
DenoiseResult denoise(Take&& take, const MarkerMesh* mesh, const DenoiseOptions& options = {},
                      const ProgressFn& progress = {});

/// Zero-phase Butterworth low-pass of one series (scipy's sosfiltfilt with
/// odd padding); NaN splits the series into runs filtered separately.
/// \throws std::invalid_argument for a cutoff outside (0, rate/2) or an odd order.
std::vector<double> butterworth_filtfilt(const std::vector<double>& x, double rate, double cutoff_hz, int order = 2);

/// NaN-aware smoothing of one series: "mean", "gaussian" or "savgol" over
/// +-half_width samples (only the present samples of a window count).
std::vector<double> smooth_series(const std::vector<double>& x, const std::string& kernel, int half_width,
                                  int savgol_order = 2);
/// The same, for kMean, kGaussian or kSavgol. \throws std::invalid_argument
/// for another kernel.
std::vector<double> smooth_series(const std::vector<double>& x, DenoiseKernel kernel, int half_width,
                                  int savgol_order = 2);

}  // namespace facecap_pcl
