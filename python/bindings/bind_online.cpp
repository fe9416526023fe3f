// SPDX-License-Identifier: MIT
// facecap_pcl bindings: the frame-by-frame cleaner.
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include "bind_util.h"
#include "bindings.h"
#include "facecap_pcl/online.h"
#include "numpy_take.h"

namespace py = pybind11;

namespace facecap_pcl {
namespace bindings {
namespace {

py::array_t<double> positions_array(const OnlineFrame& f) {
    py::array_t<double> a({static_cast<py::ssize_t>(f.positions.size() / 3), py::ssize_t{3}});
    std::copy(f.positions.begin(), f.positions.end(), a.mutable_data());
    return a;
}

}  // namespace

void bind_online(py::module_& m) {
    py::class_<OnlineOptions> o(m, "OnlineOptions");
    def_kwargs_init(o);
    o.def_readwrite("lookahead", &OnlineOptions::lookahead, "frames of look-ahead (the latency); 0: causal")
            .def_readwrite("history", &OnlineOptions::history, "past frames in the noise filter's window")
            .def_readwrite("label", &OnlineOptions::label)
            .def_readwrite("fill", &OnlineOptions::fill)
            .def_readwrite("denoise", &OnlineOptions::denoise)
            .def_readwrite("label_radius", &OnlineOptions::label_radius, "x mean edge length")
            .def_readwrite("frame_method", &OnlineOptions::frame_method)
            .def("__repr__", [](py::object self) {
                return repr_fields(self, "OnlineOptions", {"lookahead", "history", "label", "fill", "denoise"});
            });
    py::class_<OnlineFrame>(m, "OnlineFrame")
            .def_readonly("index", &OnlineFrame::index)
            .def_property_readonly("positions", &positions_array)
            .def_readonly("flags", &OnlineFrame::flags);
    py::class_<OnlineCleaner>(m, "OnlineCleaner",
                              "Frame-by-frame cleaning for live capture: push a frame, get the one that is due.")
            .def(py::init<const Take&, const OnlineOptions&, const MarkerMesh*>(), py::arg("reference_take"),
                 py::arg("options") = OnlineOptions(), py::arg("mesh") = nullptr)
            .def(
                    "push",
                    [](OnlineCleaner& c, const py::object& frame, const py::object& unlabeled) -> py::object {
                        auto p = as_points(frame, 2, 3, "frame", "(markers, 3)");
                        if (static_cast<std::size_t>(p.shape(0)) != c.num_markers())
                            throw py::value_error("frame has " + std::to_string(p.shape(0)) + " markers, the cleaner " +
                                                  std::to_string(c.num_markers()));
                        std::optional<OnlineFrame> out;
                        if (unlabeled.is_none()) {
                            out = c.push(p.data());
                        } else {
                            auto u = as_points(unlabeled, 2, 3, "unlabeled", "(points, 3)");
                            out = c.push(p.data(), u.data(), static_cast<std::size_t>(u.shape(0)));
                        }
                        if (!out) return py::none();
                        return positions_array(*out);
                    },
                    py::arg("frame"), py::arg("unlabeled") = py::none(),
                    "Push labeled positions (markers x 3, NaN where missing) and optional unlabeled points "
                    "(U x 3); returns the cleaned frame that is due (markers x 3) or None.")
            .def(
                    "flush",
                    [](OnlineCleaner& c) {
                        py::list out;
                        for (const auto& f : c.flush()) out.append(positions_array(f));
                        return out;
                    },
                    "The frames still held back, in order.")
            .def_property_readonly("last", &OnlineCleaner::last, "The last frame returned, with its index and flags.")
            .def_property_readonly("names", &OnlineCleaner::names)
            .def_property_readonly("num_markers", &OnlineCleaner::num_markers)
            .def_property_readonly("mesh", &OnlineCleaner::mesh, py::return_value_policy::reference_internal);
}

}  // namespace bindings
}  // namespace facecap_pcl
