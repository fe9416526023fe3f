// SPDX-License-Identifier: MIT
// facecap_pcl bindings: the face model (registration and per-region deformation).
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include "bind_util.h"
#include "bindings.h"
#include "facecap_pcl/face_model.h"
#include "facecap_pcl/rigid_fit.h"
#include "numpy_take.h"

namespace py = pybind11;

namespace facecap_pcl {
namespace bindings {

namespace {

// A frames x (vertices or markers) x 3 view of one of a DeformResult's buffers, kept alive by it.
py::array_t<float> frames_view(const py::object& self, std::vector<float> DeformResult::* member, bool markers) {
    auto& r = self.cast<DeformResult&>();
    const std::size_t cols = markers ? r.marker_names.size() : r.num_vertices;
    return view<float>((r.*member).data(), {static_cast<py::ssize_t>(r.num_frames), static_cast<py::ssize_t>(cols), 3},
                       self);
}

}  // namespace

void bind_face_model(py::module_& m) {
    py::class_<RegionMap>(m, "RegionMap", "Markers grouped into regions; a border marker may have weights in several.")
            .def(py::init<>())
            .def_readwrite("regions", &RegionMap::regions)
            .def_readwrite("weights", &RegionMap::weights)
            .def_readwrite("head_markers", &RegionMap::head_markers)
            .def("assign", &RegionMap::assign, py::arg("marker"), py::arg("region"), py::arg("weight") = 1.0)
            .def("members", &RegionMap::members, py::arg("region"))
            .def("validate", &RegionMap::validate)
            .def("__repr__", [](const RegionMap& r) {
                return "RegionMap(" + std::to_string(r.regions.size()) + " regions, " +
                       std::to_string(r.weights.size()) + " markers)";
            });
    py::class_<SurfacePoint>(m, "SurfacePoint", "A point on a mesh triangle.")
            .def_readonly("triangle", &SurfacePoint::triangle)
            .def_readonly("barycentric", &SurfacePoint::barycentric)
            .def_readonly("position", &SurfacePoint::position)
            .def_readonly("distance", &SurfacePoint::distance);
    py::class_<SimilarityTransform>(m, "SimilarityTransform", "x -> scale * rotation @ x + translation.")
            .def_readonly("scale", &SimilarityTransform::scale)
            .def_readonly("rotation", &SimilarityTransform::rotation)
            .def_readonly("translation", &SimilarityTransform::translation);
    m.def(
            "similarity_fit", [](const RowMatrixX3d& src, const RowMatrixX3d& dst) { return similarity_fit(src, dst); },
            py::arg("src"), py::arg("dst"), "Horn 1987 with scale: the similarity taking src onto dst.");

    py::class_<FaceModelOptions> fo(m, "FaceModelOptions");
    def_kwargs_init(fo);
    fo.def_readwrite("reference_frame", &FaceModelOptions::reference_frame)
            .def_readwrite("warp_to_markers", &FaceModelOptions::warp_to_markers)
            .def_readwrite("support", &FaceModelOptions::support)
            .def_readwrite("fade_start", &FaceModelOptions::fade_start)
            .def_readwrite("fade_end", &FaceModelOptions::fade_end);

    bind_named_enum(m, "DeformStage", "DEFORM_STAGES", deform_stage_names(), &parse_deform_stage,
                    "The deformation stages; DeformOptions.stages takes members or their names.");
    // Each of `stages`, a DeformStage or its name, as its name.
    const auto stage_names = [](const py::iterable& stages) {
        std::vector<std::string> names;
        for (const py::handle s : stages)
            names.push_back(checked_value_name(py::reinterpret_borrow<py::object>(s), &parse_deform_stage));
        return names;
    };
    py::class_<DeformOptions> dopt(m, "DeformOptions");
    dopt.def(py::init([stage_names](const py::object& stages, const py::kwargs& kwargs) {
                 DeformOptions o;
                 if (!stages.is_none()) o.stages = stage_names(stages);
                 return with_kwargs(o, kwargs);
             }),
             py::arg("stages") = py::none(),
             "DeformOptions(stages=('rigid', 'quadratic', 'rbf'), **fields); stages: DeformStage members or their "
             "names (DEFORM_STAGES).");
    dopt.def_property(
                "stages", [](const DeformOptions& o) { return o.stages; },
                [stage_names](DeformOptions& o, const py::iterable& stages) { o.stages = stage_names(stages); },
                "DeformStage members or their names, applied in DEFORM_STAGES' order ('rigid' always is).")
            .def_readwrite("quadratic", &DeformOptions::quadratic)
            .def_readwrite("warm_start", &DeformOptions::warm_start)
            .def_readwrite("exclude_markers", &DeformOptions::exclude_markers)
            .def_readwrite("count_flipped", &DeformOptions::count_flipped)
            .def_readwrite("extrapolation_radius", &DeformOptions::extrapolation_radius)
            .def_readwrite("min_markers_quadratic", &DeformOptions::min_markers_quadratic)
            .def_readwrite("min_markers_affine", &DeformOptions::min_markers_affine)
            .def_readwrite("rbf_affine", &DeformOptions::rbf_affine)
            .def_readwrite("rbf_smoothing", &DeformOptions::rbf_smoothing)
            .def("__repr__", [](py::object self) {
                return repr_fields(self, "DeformOptions", {"stages", "warm_start", "exclude_markers"});
            });

    py::class_<RegionReport> region_report(m, "RegionReport", "One region's solver record over the take.");
    def_serialization(region_report);
    region_report.def_readonly("name", &RegionReport::name)
            .def_readonly("markers", &RegionReport::markers)
            .def_readonly("status", &RegionReport::status)
            .def_readonly("iterations", &RegionReport::iterations)
            .def_readonly("final_cost", &RegionReport::final_cost)
            .def_readonly("rms_residual", &RegionReport::rms_residual)
            .def_readonly("fallback_frames", &RegionReport::fallback_frames)
            .def_readonly("not_converged", &RegionReport::not_converged)
            .def_readonly("worst_frame", &RegionReport::worst_frame)
            .def_readonly("max_rms_residual", &RegionReport::max_rms_residual)
            .def_readonly("mean_rms_residual", &RegionReport::mean_rms_residual)
            .def_readonly("max_final_cost", &RegionReport::max_final_cost)
            .def_readonly("max_iterations", &RegionReport::max_iterations)
            .def("__repr__", [](py::object self) {
                return repr_fields(self, "RegionReport",
                                   {"name", "not_converged", "max_iterations", "max_rms_residual", "worst_frame"});
            });
    py::class_<DeformReport> deform_report(m, "DeformReport");
    def_serialization(deform_report);
    deform_report.def_readonly("stages", &DeformReport::stages)
            .def_readonly("regions", &DeformReport::regions)
            .def_readonly("flipped_triangles", &DeformReport::flipped_triangles)
            .def_readonly("frames_with_flips", &DeformReport::frames_with_flips)
            .def_readonly("frames", &DeformReport::frames)
            .def_readonly("seconds", &DeformReport::seconds)
            .def("summary", &DeformReport::summary)
            .def("__repr__", [](py::object self) {
                return repr_fields(self, "DeformReport", {"stages", "frames", "frames_with_flips", "seconds"});
            });
    py::class_<DeformResult>(m, "DeformResult", "The deformed mesh over a take, in the take's units.")
            .def_property_readonly(
                    "vertices", [](py::object self) { return frames_view(self, &DeformResult::vertices, false); },
                    "frames x vertices x 3 (float32, a view of the result's memory)")
            .def_property_readonly(
                    "marker_surface",
                    [](py::object self) { return frames_view(self, &DeformResult::marker_surface, true); },
                    "frames x markers x 3: each marker's bound surface point on the deformed mesh")
            .def_readonly("marker_names", &DeformResult::marker_names)
            .def_readonly("faces", &DeformResult::faces)
            .def_readonly("rate", &DeformResult::rate)
            .def_readonly("first_frame", &DeformResult::first_frame)
            .def_readonly("units", &DeformResult::units)
            .def_readonly("report", &DeformResult::report)
            .def_property_readonly("num_frames", [](const DeformResult& r) { return r.num_frames; })
            .def_property_readonly("num_vertices", [](const DeformResult& r) { return r.num_vertices; })
            .def("__repr__", [](const DeformResult& r) {
                return "DeformResult(" + std::to_string(r.num_frames) + " frames, " + std::to_string(r.num_vertices) +
                       " vertices)";
            });

    py::class_<FaceModel>(m, "_FaceModel", "Low-level face model; use facecap_pcl.FaceModel.")
            .def(py::init([](const RowMatrixX3d& vertices, const Triangles& faces, const Take& take,
                             const RegionMap& regions, const std::map<std::string, int>& correspondences,
                             const FaceModelOptions& options) {
                     py::gil_scoped_release release;
                     return FaceModel(vertices, faces, take, regions, correspondences, options);
                 }),
                 py::arg("vertices"), py::arg("faces"), py::arg("reference_take"), py::arg("regions"),
                 py::arg("correspondences"), py::arg("options") = FaceModelOptions())
            .def(
                    "_deform",
                    [](const FaceModel& model, const Take& take, const DeformOptions& options,
                       const py::object& progress) {
                        const ProgressFn fn = python_progress(progress);
                        py::gil_scoped_release release;
                        return model.deform(take, options, fn);
                    },
                    py::arg("take"), py::arg("options") = DeformOptions(), py::arg("progress") = py::none())
            .def_property_readonly("reference_vertices", &FaceModel::reference_vertices,
                                   "The registered mesh in the take's coordinates.")
            .def_property_readonly("faces", &FaceModel::faces)
            .def_property_readonly("marker_names", &FaceModel::marker_names)
            .def_property_readonly("marker_reference", &FaceModel::marker_reference)
            .def_property_readonly("surface_points", &FaceModel::surface_points)
            .def_property_readonly("regions", &FaceModel::regions)
            .def_property_readonly("alignment", &FaceModel::alignment)
            .def_property_readonly("reference_frame", &FaceModel::reference_frame)
            .def_property_readonly("vertex_weights", &FaceModel::vertex_weights,
                                   "vertices x (regions + 1): region weights, the last column the rigid head's.")
            .def_property_readonly("marker_spacing", &FaceModel::marker_spacing);
}

}  // namespace bindings
}  // namespace facecap_pcl
