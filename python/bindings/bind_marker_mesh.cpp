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
            .def_readwrite("min_present_frames", &MarkerMeshOptions::min_present_frames,
                           "A marker present in fewer frames cannot be placed in the reference pose: "
                           "it is left out of the mesh (and reported).")
            .def("__repr__", [](py::object self) {
                return repr_fields(self, "MarkerMeshOptions",
                                   {"max_edge_ratio", "min_angle_deg", "min_present_frames"});
            });

    py::class_<LeftOutMarker>(m, "LeftOutMarker", "A marker the reference pose (and so the mesh) leaves out, and why.")
            .def_readonly("name", &LeftOutMarker::name)
            .def_readonly("present_frames", &LeftOutMarker::present_frames, "Frames in which it has a sample.")
            .def_readonly("reason", &LeftOutMarker::reason)
            .def("__repr__", [](const LeftOutMarker& l) {
                return "LeftOutMarker(name='" + l.name + "', present_frames=" + std::to_string(l.present_frames) +
                       ", reason='" + l.reason + "')";
            });
    py::class_<ReferencePose>(m, "ReferencePose", "The reference (neutral) pose of a take.")
            .def_readonly("names", &ReferencePose::names, "The markers placed, in take order.")
            .def_readonly("positions", &ReferencePose::positions, "(placed markers, 3), take units.")
            .def_readonly("frame", &ReferencePose::frame, "The take frame it is; -1: the robust pose of many frames.")
            .def_readonly("left_out", &ReferencePose::left_out)
            .def("__repr__", [](const ReferencePose& p) {
                return "ReferencePose(markers=" + std::to_string(p.names.size()) +
                       ", frame=" + std::to_string(p.frame) + ", left_out=" + std::to_string(p.left_out.size()) + ")";
            });
    m.def("neutral_pose", &neutral_pose, py::arg("neutral"), py::arg("take"), py::arg("options") = MarkerMeshOptions(),
          R"doc(The reference pose of `take` from another take of the same actor (its
neutral or range-of-motion take): reference_pose(neutral), in take's units,
over the markers both have; the take's other markers are left out.
)doc");
    m.def("reference_pose", &reference_pose, py::arg("take"), py::arg("frame") = py::none(),
          py::arg("options") = MarkerMeshOptions(), R"doc(The reference pose of a take.

Markers present in fewer than options.min_present_frames frames are left out
(``left_out``, with the reason). Of the others: the given frame's samples
(and the robust pose, aligned to them, for the markers it lacks); by default
the first frame in which all of them are present; with no such frame, the
robust pose: every frame rigidly aligned to the pose on the markers it
shares with it, and each marker's geometric median, twice over. A rigid
motion of the whole take moves the pose the same way.
)doc");

    py::class_<MarkerMesh>(m, "MarkerMesh", R"doc(
Triangle mesh over the markers of a reference (neutral) pose.

Build it with MarkerMesh.from_take(take) or MarkerMesh.load(path, take), or
from arrays: MarkerMesh(names, reference, triangles).
)doc")
            .def(py::init([](std::vector<std::string> names, const py::object& reference, const Triangles& triangles) {
                     auto ref = as_points(reference, 2, 3, "reference", "(markers, 3)");
                     RowMatrixX3d r(ref.shape(0), 3);
                     std::copy_n(ref.data(), ref.size(), r.data());
                     return MarkerMesh(std::move(names), r, triangles);
                 }),
                 py::arg("names"), py::arg("reference"), py::arg("triangles"))
            .def_static(
                    "from_take",
                    [](const Take& take, std::optional<std::size_t> reference_frame, const MarkerMeshOptions& options) {
                        return MarkerMesh::from_take(take, reference_frame, options);
                    },
                    py::arg("take"), py::arg("reference_frame") = py::none(), py::arg("options") = MarkerMeshOptions(),
                    R"doc(Triangulate the reference pose of a take.

Parameters
----------
take : Take
reference_frame : int, optional
    Default: the first frame in which every marker that can be placed is
    present, or with none, the robust pose of many frames (reference_pose).
    Markers that cannot be placed are left out (``mesh.left_out``).
options : MarkerMeshOptions, optional

Raises
------
ValueError
    Fewer than three markers that can be placed, or collinear markers.
)doc")
            .def_static("from_pose", &MarkerMesh::from_pose, py::arg("pose"), py::arg("options") = MarkerMeshOptions(),
                        "Triangulate a ReferencePose (reference_pose or neutral_pose), as from_take does.")
            .def_static(
                    "load",
                    [](const std::filesystem::path& path, const Take& take,
                       std::optional<std::size_t> reference_frame) {
                        return MarkerMesh::load(path.string(), take, reference_frame);
                    },
                    py::arg("path"), py::arg("take"), py::arg("reference_frame") = py::none(),
                    "Read a topology file (triangles of marker names); positions from `take`.")
            .def(
                    "save", [](const MarkerMesh& mesh, const std::filesystem::path& path) { mesh.save(path.string()); },
                    py::arg("path"), "Write the topology as triangles of marker names (atomically).")
            .def_property_readonly("names", &MarkerMesh::names)
            .def_property_readonly("reference", &MarkerMesh::reference, "(markers, 3) reference pose.")
            .def_property_readonly("triangles", &MarkerMesh::triangles, "(triangles, 3) marker indices.")
            .def_property_readonly("edges", &MarkerMesh::edges)
            .def_property_readonly("mean_edge_length", &MarkerMesh::mean_edge_length,
                                   "Mean edge length in the reference pose (take units).")
            .def_property_readonly(
                    "reference_frame", &MarkerMesh::reference_frame,
                    "The take frame of the reference pose; -1: given, or the robust pose of many frames.")
            .def_property_readonly(
                    "left_out", &MarkerMesh::left_out,
                    "The take's markers the mesh leaves out (LeftOutMarker: name, present_frames, reason).")
            .def_property_readonly("num_markers", &MarkerMesh::num_markers)
            .def("neighbors", &MarkerMesh::neighbors, py::arg("i"), "Sorted 1-ring neighbors of marker i.")
            .def("on_boundary", &MarkerMesh::on_boundary, py::arg("i"))
            .def("__repr__", [](const MarkerMesh& mesh) {
                return "MarkerMesh(markers=" + std::to_string(mesh.num_markers()) +
                       ", triangles=" + std::to_string(mesh.triangles().rows()) +
                       ", mean_edge_length=" + std::to_string(mesh.mean_edge_length()) + ")";
            });

    bind_named_enum(m, "FrameMethod", "FRAME_METHODS", frame_method_names(), &parse_frame_method,
                    "How a marker's local frame is built from its present neighbours.");
    bind_named_enum(m, "NeighborWeighting", "WEIGHTINGS", weighting_names(), &parse_weighting,
                    "How the neighbours' estimates of a marker are combined.");
    py::class_<LocalPredictor>(m, "LocalPredictor",
                               "Predicts markers from their present neighbors (Park 2010 Eqs. 2-3).")
            .def(py::init([](const MarkerMesh& mesh, const py::object& frame_method, const py::object& weighting,
                             double residual_floor) {
                     return LocalPredictor(mesh, parse_frame_method(enum_value_name<FrameMethod>(frame_method)),
                                           parse_weighting(enum_value_name<NeighborWeighting>(weighting)),
                                           residual_floor);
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
