// SPDX-License-Identifier: MIT
// facecap_pcl bindings: fill_gaps.
#include <pybind11/stl.h>

#include "bind_util.h"
#include "bindings.h"
#include "facecap_pcl/gap_filling.h"
#include "facecap_pcl/local_coords.h"

namespace py = pybind11;

namespace facecap_pcl {
namespace bindings {

void bind_gap_filling(py::module_& m) {
    bind_named_enum(m, "FillMethod", "FILL_METHODS", fill_method_names(), &parse_fill_method,
                    "The gap-fill methods; GapFillOptions.method takes a member or its name.");
    py::class_<GapFillOptions> opts(m, "GapFillOptions", "Options for fill_gaps.");
    def_kwargs_init(opts);
    def_named_option(opts, "method", &GapFillOptions::method, &parse_fill_method,
                     "A FillMethod or its name: 'local' (default), 'local_neutral', 'pca_global', 'park2010', "
                     "'pca_ph2006', 'pattern', 'rigid', 'gloersen2016', 'linear' or 'spline' (FILL_METHODS).");
    def_neighbor_options(opts, true);
    opts.def_readwrite("max_gap_frames", &GapFillOptions::max_gap_frames, "Longer gaps stay missing (0: no limit).")
            .def_readwrite("max_gap_s", &GapFillOptions::max_gap_s, "The same limit in seconds (0: none).")
            .def_readwrite("max_edge_gap_s", &GapFillOptions::max_edge_gap_s,
                           "Edge gaps (before a marker's first sample or after its last) longer than this (s) "
                           "stay missing and are reported (0: no limit).")
            .def_readwrite("min_neighbors", &GapFillOptions::min_neighbors, "Neighbors needed to estimate a marker.")
            .def_readwrite("blend_window_s", &GapFillOptions::blend_window_s,
                           "'local': d at a gap end is averaged over this many seconds.")
            .def_readwrite("threads", &GapFillOptions::threads,
                           "threads across gaps and frames (0: all cores); the result does not depend on it")
            .def("__repr__", [](py::object self) {
                return repr_fields(self, "GapFillOptions",
                                   {"method", "frame_method", "weighting", "max_gap_frames", "max_gap_s",
                                    "max_edge_gap_s", "min_neighbors"});
            });

    py::class_<UnfilledGap>(m, "UnfilledGap", "A run of samples that stayed missing.")
            .def_readonly("marker", &UnfilledGap::marker)
            .def_readonly("first", &UnfilledGap::first)
            .def_readonly("length", &UnfilledGap::length)
            .def_readonly("reason", &UnfilledGap::reason)
            .def("__repr__", [](py::object self) {
                return repr_fields(self, "UnfilledGap", {"marker", "first", "length", "reason"});
            });

    py::class_<FilledGap>(m, "FilledGap",
                          "A gap that was filled (fully or partly), with the fill's estimate of its error.")
            .def_readonly("marker", &FilledGap::marker)
            .def_readonly("first", &FilledGap::first, "First missing frame (0-based).")
            .def_readonly("length", &FilledGap::length, "Frames of the gap.")
            .def_readonly("expected_error", &FilledGap::expected_error,
                          "Predicted RMS 3-D error per filled sample (take units), from the calibration 'local' "
                          "runs to weigh its estimators; NaN for the other methods.")
            .def_readonly("error_bound90", &FilledGap::error_bound90,
                          "Calibrated 90% upper bound on the RMS error (take units); NaN for the other methods.")
            .def_readonly("estimators", &FilledGap::estimators,
                          "The estimators that got weight ([method] for a method without a calibration).")
            .def_readonly("weights", &FilledGap::weights, "Their weights (summing to 1).")
            .def("__repr__", [](py::object self) {
                return repr_fields(self, "FilledGap", {"marker", "first", "length", "expected_error", "error_bound90"});
            });

    py::class_<GapFillReport> gap_fill_report(m, "GapFillReport");
    def_serialization(gap_fill_report);
    gap_fill_report.def_readonly("method", &GapFillReport::method)
            .def_readonly("units", &GapFillReport::units, "The take's units, those of every length in the report.")
            .def_readonly("filled", &GapFillReport::filled)
            .def_readonly("still_missing", &GapFillReport::still_missing)
            .def_readonly("unfilled", &GapFillReport::unfilled)
            .def_readonly("filled_per_marker", &GapFillReport::filled_per_marker)
            .def_readonly("from_fills", &GapFillReport::from_fills,
                          "samples filled with fewer than min_neighbors captured neighbors (from filled ones)")
            .def_readonly("from_fills_per_marker", &GapFillReport::from_fills_per_marker)
            .def_readonly("gaps", &GapFillReport::gaps, "Every gap (partly) filled, in marker then frame order.")
            .def("__repr__", [](py::object self) {
                return repr_fields(self, "GapFillReport", {"method", "filled", "still_missing", "from_fills"});
            });

    py::class_<GapFillResult>(m, "GapFillResult")
            .def_readonly("take", &GapFillResult::take)
            .def_readonly("report", &GapFillResult::report)
            .def("__repr__", [](py::object self) {
                return "GapFillResult(take=" + std::string(py::repr(self.attr("take"))) +
                       ", report=" + std::string(py::repr(self.attr("report"))) + ")";
            });

    m.def(
            "fill_gaps",
            [](const Take& take, const MarkerMesh* mesh, const GapFillOptions& options) {
                return fill_gaps(take, mesh, options);
            },
            py::arg("take"), py::arg("mesh") = nullptr, py::arg("options") = GapFillOptions(),
            py::call_guard<py::gil_scoped_release>(), R"doc(Fill missing samples.

Parameters
----------
take : Take
mesh : MarkerMesh, optional
    Default: MarkerMesh.from_take(take) (not needed for linear/spline).
options : GapFillOptions, optional

Returns
-------
GapFillResult
    ``result.take`` (a new take; filled samples carry FILLED) and
    ``result.report`` (counts, unfilled gaps with reasons).
)doc");
}

}  // namespace bindings
}  // namespace facecap_pcl
