// SPDX-License-Identifier: MIT
// facecap_pcl bindings: label and clean.
#include <pybind11/stl.h>

#include "bind_util.h"
#include "bindings.h"
#include "detail/labeling.h"
#include "facecap_pcl/labeling.h"
#include "facecap_pcl/local_coords.h"
#include "facecap_pcl/pipeline.h"

namespace py = pybind11;

namespace facecap_pcl {
namespace bindings {

void bind_labeling(py::module_& m) {
    py::class_<LabelOptions> lo(m, "LabelOptions", "Options for label.");
    def_kwargs_init(lo);
    def_neighbor_options(lo);
    lo.def_readwrite("threshold_ratio", &LabelOptions::threshold_ratio,
                     "Candidate radius as a fraction of the mesh's mean edge length (paper: 0.5).")
            .def_readwrite("accept_ratio", &LabelOptions::accept_ratio,
                           "Largest whole-span mean distance accepted, as a fraction of the mean edge.")
            .def_readwrite("min_evidence_frames", &LabelOptions::min_evidence_frames)
            .def_readwrite("max_outlier_fraction", &LabelOptions::max_outlier_fraction,
                           "Largest fraction of a fragment's samples allowed beyond the threshold.")
            .def_readwrite("min_evidence", &LabelOptions::min_evidence,
                           "Smallest fraction of a fragment's samples that must be checkable.")
            .def_readwrite("min_neighbors", &LabelOptions::min_neighbors)
            .def_readwrite("probe_interval_s", &LabelOptions::probe_interval_s)
            .def_readwrite("continuity_s", &LabelOptions::continuity_s,
                           "Carry the local deformation d across gaps up to this many seconds (0: paper).")
            .def_readwrite("fix_swaps", &LabelOptions::fix_swaps)
            .def_readwrite("swap_check_stride", &LabelOptions::swap_check_stride,
                           "The swap check looks at every n-th frame and where trajectories break, then spreads "
                           "around what it flags (1: every frame).")
            .def_readwrite("threads", &LabelOptions::threads,
                           "threads for the swap check, across frames (0: all cores); the result does not depend on it")
            .def_readwrite("max_rounds", &LabelOptions::max_rounds)
            .def("__repr__", [](py::object self) {
                return repr_fields(self, "LabelOptions",
                                   {"threshold_ratio", "max_outlier_fraction", "min_evidence", "fix_swaps"});
            });
    py::class_<LabelAssignment>(m, "LabelAssignment")
            .def_readonly("fragment", &LabelAssignment::fragment)
            .def_readonly("marker", &LabelAssignment::marker)
            .def_readonly("first", &LabelAssignment::first)
            .def_readonly("last", &LabelAssignment::last)
            .def_readonly("samples", &LabelAssignment::samples)
            .def_readonly("mean_distance", &LabelAssignment::mean_distance,
                          "Mean distance to the marker's estimate over the fragment's span (take units).")
            .def_readonly("second_marker", &LabelAssignment::second_marker,
                          "The next best marker the fragment was judged against ('' if none).")
            .def_readonly("margin", &LabelAssignment::margin,
                          "second_marker's mean distance - mean_distance (take units); negative where a nearer "
                          "marker was turned down, NaN if no other marker was judged.")
            .def("__repr__", [](py::object self) {
                return repr_fields(self, "LabelAssignment",
                                   {"fragment", "marker", "first", "last", "mean_distance", "margin"});
            });
    py::class_<LabelRejection>(m, "LabelRejection")
            .def_readonly("fragment", &LabelRejection::fragment)
            .def_readonly("first", &LabelRejection::first)
            .def_readonly("last", &LabelRejection::last)
            .def_readonly("samples", &LabelRejection::samples)
            .def_readonly("reason", &LabelRejection::reason)
            .def_readonly("nearest_marker", &LabelRejection::nearest_marker)
            .def_readonly("nearest_mean_distance", &LabelRejection::nearest_mean_distance)
            .def("__repr__", [](py::object self) {
                return repr_fields(self, "LabelRejection", {"fragment", "first", "last", "reason"});
            });
    py::class_<SwapFix>(m, "SwapFix")
            .def_readonly("marker_a", &SwapFix::marker_a)
            .def_readonly("marker_b", &SwapFix::marker_b)
            .def_readonly("first", &SwapFix::first)
            .def_readonly("last", &SwapFix::last)
            .def("__repr__", [](py::object self) {
                return repr_fields(self, "SwapFix", {"marker_a", "marker_b", "first", "last"});
            });
    py::class_<LabelReport> label_report(m, "LabelReport");
    def_serialization(label_report);
    label_report.def_readonly("units", &LabelReport::units, "The take's units, those of every distance here.")
            .def_readonly("threshold", &LabelReport::threshold)
            .def_readonly("labeled_samples", &LabelReport::labeled_samples)
            .def_readonly("rounds", &LabelReport::rounds)
            .def_readonly("assignments", &LabelReport::assignments)
            .def_readonly("rejections", &LabelReport::rejections)
            .def_readonly("swaps", &LabelReport::swaps)
            .def_readonly("swap_check_frames", &LabelReport::swap_check_frames, "frames the swap check looked at")
            .def("__repr__", [](const LabelReport& r) {
                return "LabelReport(assignments=" + std::to_string(r.assignments.size()) +
                       ", rejections=" + std::to_string(r.rejections.size()) +
                       ", swaps=" + std::to_string(r.swaps.size()) + ")";
            });
    py::class_<LabelResult>(m, "LabelResult")
            .def_readonly("take", &LabelResult::take)
            .def_readonly("report", &LabelResult::report);
    // Private, for the test that checks the incremental rounds against rounds
    // that redo everything (detail::label_redoing_rounds).
    m.def("_label_redoing_rounds", &detail::label_redoing_rounds, py::arg("take"), py::arg("mesh"),
          py::arg("options") = LabelOptions(), py::call_guard<py::gil_scoped_release>());
    m.def(
            "label",
            [](const Take& take, const MarkerMesh* mesh, const LabelOptions& options) {
                return label(take, mesh, options);
            },
            py::arg("take"), py::arg("mesh") = nullptr, py::arg("options") = LabelOptions(),
            py::call_guard<py::gil_scoped_release>(), R"doc(Join unlabeled fragments to their markers (§4.2).

Each missing marker is estimated from its present neighbors; a k-d tree
(pcl::KdTreeFLANN) over each probe frame's unlabeled points finds the
fragments within the threshold. A candidate is accepted only if it does not
overlap the marker's trajectory and stays near the estimate over its whole
span; when two markers want one fragment the better mean fit wins. Swaps
between labeled markers are undone first.

Returns
-------
LabelResult
    ``result.take`` (joined samples carry LABELED; rejected fragments stay
    in ``take.unlabeled``) and ``result.report`` (assignments, rejections
    with reasons, swaps).
)doc");

    py::class_<CleanOptions> co(m, "CleanOptions", "Options for clean: which stages run, and theirs.");
    def_kwargs_init(co);
    co.def_readwrite("label", &CleanOptions::label)
            .def_readwrite("fill", &CleanOptions::fill)
            .def_readwrite("denoise", &CleanOptions::denoise)
            .def_readwrite("label_options", &CleanOptions::label_options)
            .def_readwrite("fill_options", &CleanOptions::fill_options)
            .def_readwrite("denoise_options", &CleanOptions::denoise_options)
            .def_readwrite("mesh_options", &CleanOptions::mesh_options)
            .def_readwrite("drop_unseen", &CleanOptions::drop_unseen,
                           "drop the markers the mesh leaves out (never present, or too rarely to be placed) from "
                           "the output; False: they stay in it as they are")
            .def_readwrite("reference_frame", &CleanOptions::reference_frame,
                           "frame of the reference pose (None: the first frame with every marker that can be "
                           "placed, or the robust pose of many frames)")
            .def_readwrite("threads", &CleanOptions::threads, "threads for gap filling and denoising (0: all cores)")
            .def_static("fast", &CleanOptions::fast,
                        "A preset for previews of long takes: 2-6x less CPU time, less accurate "
                        "(docs/performance.md). The fill's local_neutral estimate, one smoothing round, "
                        "no swap check and no spike test; fragments are still re-attached.")
            .def("__repr__",
                 [](py::object self) { return repr_fields(self, "CleanOptions", {"label", "fill", "denoise"}); });
    py::class_<CleanReport> clean_report(m, "CleanReport");
    def_serialization(clean_report);
    clean_report.def_readonly("units", &CleanReport::units, "The take's units, those of every length in the report.")
            .def_readonly("labeled", &CleanReport::labeled)
            .def_readonly("filled", &CleanReport::filled)
            .def_readonly("denoised", &CleanReport::denoised)
            .def_readonly("left_out", &CleanReport::left_out,
                          "markers the mesh leaves out (never present, or too rarely to be placed), with the reason")
            .def_readonly("warnings", &CleanReport::warnings,
                          "what the reader found unusual, and what the clean found doubtful about its input")
            .def_readonly("label", &CleanReport::label)
            .def_readonly("fill", &CleanReport::fill)
            .def_readonly("denoise", &CleanReport::denoise)
            .def_readonly("frames", &CleanReport::frames)
            .def_readonly("markers", &CleanReport::markers)
            .def_readonly("missing_before", &CleanReport::missing_before)
            .def_readonly("missing_after", &CleanReport::missing_after)
            .def("__repr__", [](py::object self) {
                return repr_fields(self, "CleanReport", {"frames", "markers", "missing_before", "missing_after"});
            });
    py::class_<CleanResult>(m, "CleanResult")
            .def_readonly("take", &CleanResult::take)
            .def_readonly("mesh", &CleanResult::mesh)
            .def_readonly("report", &CleanResult::report);
    m.def(
            "_clean",
            [](const Take& take, const MarkerMesh* mesh, const CleanOptions& options, py::object progress) {
                const ProgressFn fn = python_progress(progress);
                py::gil_scoped_release release;
                return clean(take, mesh, options, fn);
            },
            py::arg("take"), py::arg("mesh") = nullptr, py::arg("options") = CleanOptions(),
            py::arg("progress") = py::none(), "Low-level pipeline; use facecap_pcl.clean.");
}

}  // namespace bindings
}  // namespace facecap_pcl
