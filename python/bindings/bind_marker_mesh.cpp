// SPDX-License-Identifier: MIT
// facecap_pcl bindings: MarkerMesh, LocalPredictor, local_coordinates.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>
#include <pybind11/stl/filesystem.h>

#include <filesystem>

#include "bind_util.h"
#include "bindings.h"
#include "facecap_pcl/local_coords.h"
#include "facecap_pcl/marker_mesh.h"
#include "numpy_take.h"

namespace py = pybind11;

namespace facecap_pcl {
namespace bindings {

void bind_marker_mesh(py::module_& m) {
    py::class_<MarkerMeshOptions> opts(m, "MarkerMeshOptions", "Options for MarkerMesh.from_take.");
    def_kwargs_init(opts);
    opts.def_readwrite("max_edge_ratio", &MarkerMeshOptions::max_edge_ratio,
                       "Peel boundary triangles whose longest edge exceeds this x the median edge.")
            .def_readwrite("min_angle_deg", &MarkerMeshOptions::min_angle_deg,
                           "Peel boundary slivers with a smaller angle (degrees).")
            .def("__repr__", [](py::object self) {
                return repr_fields(self, "MarkerMeshOptions", {"max_edge_ratio", "min_angle_deg"});
            });

    py::class_<MarkerMesh>(m, "MarkerMesh", R"doc(
Triangle mesh over the markers of a reference (neutral) pose.

Build it with MarkerMesh.from_take(take) or MarkerMesh.load(path, take), or
from arrays: MarkerMesh(names, reference, triangles).
)doc")
            .def(py::init([](std::vector<std::string> names, const py::object& reference,
                             const Triangles& triangles) {
                     auto ref = as_points(reference, 2, 3, "reference", "(markers, 3)");
                     RowMatrixX3d r(ref.shape(0), 3);
                     std::copy_n(ref.data(), ref.size(), r.data());
                     return MarkerMesh(std::move(names), r, triangles);
                 }),
                 py::arg("names"), py::arg("reference"), py::arg("triangles"))
            .def_static(
                    "from_take",
                    [](const Take& take, std::optional<std::size_t> reference_frame,
                       const MarkerMeshOptions& options) {
                        return MarkerMesh::from_take(take, reference_frame, options);
                    },
                    py::arg("take"), py::arg("reference_frame") = py::none(),
                    py::arg("options") = MarkerMeshOptions(),
                    R"doc(Triangulate the reference pose of a take.

Parameters
----------
take : Take
reference_frame : int, optional
    Default: the first frame in which every marker is present.
options : MarkerMeshOptions, optional

Raises
------
ValueError
    No frame has every marker (or the given one lacks some, named), fewer
    than three markers, or collinear markers.
)doc")
            .def_static(
                    "load",
                    [](const std::filesystem::path& path, const Take& take,
                       std::optional<std::size_t> reference_frame) {
                        return MarkerMesh::load(path.string(), take, reference_frame);
                    },
                    py::arg("path"), py::arg("take"), py::arg("reference_frame") = py::none(),
                    "Read a topology file (triangles of marker names); positions from `take`.")
            .def(
                    "save",
                    [](const MarkerMesh& mesh, const std::filesystem::path& path) { mesh.save(path.string()); },
                    py::arg("path"), "Write the topology as triangles of marker names (atomically).")
            .def_property_readonly("names", &MarkerMesh::names)
            .def_property_readonly("reference", &MarkerMesh::reference, "(markers, 3) reference pose.")
            .def_property_readonly("triangles", &MarkerMesh::triangles, "(triangles, 3) marker indices.")
            .def_property_readonly("edges", &MarkerMesh::edges)
            .def_property_readonly("mean_edge_length", &MarkerMesh::mean_edge_length,
                                   "Mean edge length in the reference pose (take units).")
            .def_property_readonly("reference_frame", &MarkerMesh::reference_frame)
            .def_property_readonly("num_markers", &MarkerMesh::num_markers)
            .def("neighbors", &MarkerMesh::neighbors, py::arg("i"), "Sorted 1-ring neighbors of marker i.")
            .def("on_boundary", &MarkerMesh::on_boundary, py::arg("i"))
            .def("__repr__", [](const MarkerMesh& mesh) {
                return "MarkerMesh(markers=" + std::to_string(mesh.num_markers()) + ", triangles=" +
                       std::to_string(mesh.triangles().rows()) + ", mean_edge_length=" +
                       std::to_string(mesh.mean_edge_length()) + ")";
            });

    py::class_<LocalPredictor>(m, "LocalPredictor",
                               "Predicts markers from their present neighbors (Park 2010 Eqs. 2-3).")
            .def(py::init([](const MarkerMesh& mesh, const std::string& frame_method,
                             const std::string& weighting, double residual_floor) {
                     return LocalPredictor(mesh, parse_frame_method(frame_method),
                                           parse_weighting(weighting), residual_floor);
                 }),
                 py::arg("mesh"), py::arg("frame_method") = "fit", py::arg("weighting") = "uniform",
                 py::arg("residual_floor") = 0.03, py::keep_alive<1, 2>())
            .def(
                    "predict",
                    [](const LocalPredictor& p, const py::object& positions, int marker) -> py::object {
                        auto pos = as_points(positions, 2, 3, "positions", "(markers, 3)");
                        if (static_cast<std::size_t>(pos.shape(0)) != p.mesh().num_markers())
                            throw py::value_error("positions must have one row per mesh marker");
                        if (marker < 0 || static_cast<std::size_t>(marker) >= p.mesh().num_markers())
                            throw py::index_error("no marker " + std::to_string(marker));
                        Eigen::Vector3d out;
                        const int n = p.predict(marker, pos.data(), &out);
                        if (n == 0) return py::make_tuple(py::none(), 0);
                        return py::make_tuple(out, n);
                    },
                    py::arg("positions"), py::arg("marker"),
                    R"doc(Estimate one marker from its present neighbors.

Parameters
----------
positions : (markers, 3) array in mesh order, NaN where missing
marker : int

Returns
-------
(position, n) : the mean estimate (or None) and how many neighbors gave one.
)doc");

    m.def(
            "local_coordinates",
            [](const Take& take, const MarkerMesh& mesh, const std::string& frame_method) {
                LocalCoordinates lc = local_coordinates(take, mesh, parse_frame_method(frame_method));
                py::array_t<double> values({static_cast<py::ssize_t>(take.num_frames()),
                                            static_cast<py::ssize_t>(lc.edges.size()), py::ssize_t{3}});
                std::copy(lc.values.begin(), lc.values.end(), values.mutable_data());
                return py::make_tuple(values, lc.edges);
            },
            py::arg("take"), py::arg("mesh"), py::arg("frame_method") = "fit",
            R"doc(Local coordinates (Eq. 1) of every directed mesh edge at every frame.

Returns
-------
values : (frames, edges, 3) array, NaN where unavailable
edges : list of (i, j) mesh marker indices
)doc");
}

}  // namespace bindings
}  // namespace facecap_pcl
