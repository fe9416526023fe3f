// SPDX-License-Identifier: MIT
// facecap_pcl bindings: denoise and its filters.
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include "bind_util.h"
#include "bindings.h"
#include "facecap_pcl/denoising.h"
#include "facecap_pcl/local_coords.h"

namespace py = pybind11;

namespace facecap_pcl {
namespace bindings {

void bind_denoising(py::module_& m) {
    py::enum_<CutoffChoice>(m, "CutoffChoice", "How the butterworth cutoff is chosen where cutoff_hz is 0.")
            .value("FROM_NOISE", CutoffChoice::kFromNoise,
                   "the least expected error for the take's own noise (Stein's unbiased risk of the filtered d)")
            .value("MEAN_WINDOW", CutoffChoice::kMeanWindow, "the mean window's -3 dB cutoff, 0.443 rate / (2k + 1)");
    bind_named_enum(m, "DenoiseKernel", "DENOISE_KERNELS", denoise_kernel_names(), &parse_denoise_kernel,
                    "How denoise smooths over time; DenoiseOptions.kernel takes a member or its name.");
    py::class_<DenoiseOptions> opts(m, "DenoiseOptions", "Options for denoise.");
    def_kwargs_init(opts);
    def_named_option(opts, "kernel", &DenoiseOptions::kernel, &parse_denoise_kernel,
                     "A DenoiseKernel or its name: 'butterworth' (default), 'mean' (the paper's Eq. 5), 'gaussian', "
                     "'savgol', or 'butterworth_global' (DENOISE_KERNELS).");
    def_neighbor_options(opts);
    opts.def_readwrite("half_width_s", &DenoiseOptions::half_width_s,
                       "Window half-width in seconds (paper: 5 frames at 120 Hz).")
            .def_readwrite("cutoff_hz", &DenoiseOptions::cutoff_hz,
                           "Butterworth cutoff in Hz (0: chosen by cutoff_choice; butterworth_global: the mean "
                           "window's -3 dB cutoff).")
            .def_readwrite("cutoff_choice", &DenoiseOptions::cutoff_choice,
                           "CutoffChoice.FROM_NOISE (default) or CutoffChoice.MEAN_WINDOW, where cutoff_hz is 0.")
            .def_readwrite("butterworth_order", &DenoiseOptions::butterworth_order)
            .def_readwrite("savgol_order", &DenoiseOptions::savgol_order)
            .def_readwrite("iterations", &DenoiseOptions::iterations,
                           "Rounds of p <- p^(p) + S(p_captured - p^(p)); 1 is the paper's Eq. 6.")
            .def_readwrite("min_neighbors", &DenoiseOptions::min_neighbors)
            .def_readwrite("target_in_frames", &DenoiseOptions::target_in_frames,
                           "True (default): in the smoothing rounds, each neighbor's rotation is fitted with the "
                           "marker among its neighbors (one fit per marker and frame); False: without it. "
                           "Spikes are always judged without it.")
            .def_readwrite("reject_spikes", &DenoiseOptions::reject_spikes)
            .def_readwrite("spike_z", &DenoiseOptions::spike_z, "Robust z-score above which a sample is a spike.")
            .def_readwrite("spike_min", &DenoiseOptions::spike_min,
                           "...and its jump exceeds this x the mean edge length.")
            .def_readwrite("max_correction", &DenoiseOptions::max_correction,
                           "No captured sample moves more than this (take units); a larger correction leaves it "
                           "as captured, reported as a suspect. 0: max_correction_noise_ratio x the larger of the "
                           "noise level and the noise correction (DenoiseReport); inf: no bound.")
            .def_readwrite("max_correction_noise_ratio", &DenoiseOptions::max_correction_noise_ratio,
                           "The default max_correction in units of the larger of the report's noise_level and "
                           "noise_correction.")
            .def_readwrite("threads", &DenoiseOptions::threads,
                           "threads across frames and markers (0: all cores); the result does not depend on it")
            .def("__repr__", [](py::object self) {
                return repr_fields(self, "DenoiseOptions",
                                   {"kernel", "half_width_s", "cutoff_hz", "cutoff_choice", "reject_spikes", "spike_z",
                                    "max_correction"});
            });
    py::enum_<SuspectKind>(m, "SuspectKind", "Why a run of samples was left as captured.")
            .value("LARGE_CORRECTION", SuspectKind::kLargeCorrection,
                   "the smoothing would move it by more than max_correction")
            .value("SPIKE_REPAIR", SuspectKind::kSpikeRepair,
                   "a spike whose repair would take it farther from its own trajectory");
    py::class_<Suspect>(m, "Suspect", "A run of one marker's captured samples the denoiser doubts, left as they are.")
            .def_readonly("marker", &Suspect::marker)
            .def_readonly("first", &Suspect::first, "First frame (0-based).")
            .def_readonly("length", &Suspect::length, "Frames in the run.")
            .def_readonly("largest", &Suspect::largest, "The largest correction it would have made (take units).")
            .def_readonly("kind", &Suspect::kind)
            .def("__repr__", [](py::object self) {
                return repr_fields(self, "Suspect", {"marker", "first", "length", "largest", "kind"});
            });
    py::class_<Spike>(m, "Spike", "A rejected spike.")
            .def_readonly("marker", &Spike::marker)
            .def_readonly("frame", &Spike::frame)
            .def_readonly("size", &Spike::size)
            .def_readonly("refilled", &Spike::refilled)
            .def("__repr__",
                 [](py::object self) { return repr_fields(self, "Spike", {"marker", "frame", "size", "refilled"}); });
    py::class_<DenoiseReport> denoise_report(m, "DenoiseReport");
    def_serialization(denoise_report);
    denoise_report.def_readonly("units", &DenoiseReport::units, "The take's units, those of every length here.")
            .def_readonly("kernel", &DenoiseReport::kernel)
            .def_readonly("half_width_frames", &DenoiseReport::half_width_frames)
            .def_readonly("iterations", &DenoiseReport::iterations, "Rounds actually used.")
            .def_readonly("cutoff_hz", &DenoiseReport::cutoff_hz, "The cutoff used (butterworth kernels), Hz.")
            .def_readonly("d_noise", &DenoiseReport::d_noise,
                          "Noise of the first round's local deformation d per coordinate (take units), from its "
                          "median 3-D second difference.")
            .def_readonly("filtered", &DenoiseReport::filtered)
            .def_readonly("unfiltered", &DenoiseReport::unfiltered)
            .def_readonly("spikes_removed", &DenoiseReport::spikes_removed)
            .def_readonly("spikes", &DenoiseReport::spikes)
            .def_readonly("noise_level", &DenoiseReport::noise_level,
                          "Median 3-D second difference of the captured samples (take units).")
            .def_readonly("noise_correction", &DenoiseReport::noise_correction,
                          "The largest correction removing noise of d_noise makes with this filter: 5.54 standard "
                          "deviations of it (take units).")
            .def_readonly("max_correction", &DenoiseReport::max_correction, "The bound applied (take units).")
            .def_readonly("suspect_samples", &DenoiseReport::suspect_samples, "Samples left as captured.")
            .def_readonly("suspects", &DenoiseReport::suspects)
            .def_readonly("largest_correction", &DenoiseReport::largest_correction,
                          "Per marker (take order): the largest |denoised - captured| over its captured samples "
                          "(take units).")
            .def_readonly("largest_correction_frame", &DenoiseReport::largest_correction_frame,
                          "Per marker: the frame of it (0 where no sample moved).")
            .def("__repr__", [](py::object self) {
                return repr_fields(self, "DenoiseReport",
                                   {"kernel", "half_width_frames", "cutoff_hz", "filtered", "unfiltered",
                                    "spikes_removed", "suspect_samples"});
            });
    py::class_<DenoiseResult>(m, "DenoiseResult")
            .def_readonly("take", &DenoiseResult::take)
            .def_readonly("report", &DenoiseResult::report);

    m.def(
            "denoise",
            [](const Take& take, const MarkerMesh* mesh, const DenoiseOptions& options) {
                return denoise(take, mesh, options);
            },
            py::arg("take"), py::arg("mesh") = nullptr, py::arg("options") = DenoiseOptions(),
            py::call_guard<py::gil_scoped_release>(), R"doc(Remove noise in local coordinates (Eqs. 4-6).

The local deformation d = p - p^ (captured minus the neighbors' estimate) is
smoothed over time and put back on the estimate, so a rigid motion keeps the
face's shape and nothing lags. Spikes are treated as missing and refilled.

Returns
-------
DenoiseResult
    ``result.take`` (changed samples carry FILTERED; refilled spikes also
    FILLED) and ``result.report``.
)doc");
    m.def(
            "butterworth_filtfilt",
            [](const std::vector<double>& x, double rate, double cutoff_hz, int order) {
                return butterworth_filtfilt(x, rate, cutoff_hz, order);
            },
            py::arg("x"), py::arg("rate"), py::arg("cutoff_hz"), py::arg("order") = 2,
            "Zero-phase Butterworth low-pass of a series (NaN splits it into runs).");
    m.def("smooth_series", py::overload_cast<const std::vector<double>&, DenoiseKernel, int, int>(&smooth_series),
          py::arg("x"), py::arg("kernel"), py::arg("half_width"), py::arg("savgol_order") = 2,
          "NaN-aware mean / gaussian / savgol smoothing of a series (kernel: a DenoiseKernel or its name).");
    m.def("smooth_series", py::overload_cast<const std::vector<double>&, const std::string&, int, int>(&smooth_series),
          py::arg("x"), py::arg("kernel"), py::arg("half_width"), py::arg("savgol_order") = 2);
}

}  // namespace bindings
}  // namespace facecap_pcl
