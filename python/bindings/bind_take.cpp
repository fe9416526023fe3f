// SPDX-License-Identifier: MIT
// facecap_pcl bindings: Take, SampleFlag, Gap, point clouds.
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <cmath>
#include <iomanip>
#include <sstream>

#include "bindings.h"
#include "facecap_pcl/point_cloud.h"
#include "facecap_pcl/take.h"
#include "numpy_take.h"

namespace py = pybind11;

namespace facecap_pcl {
namespace bindings {
namespace {

// Inf is not a position: treat it as missing, as NaN is.
void infinite_as_missing(std::vector<double>& xyz) {
    for (double& v : xyz)
        if (!std::isfinite(v)) v = std::nan("");
}

Take make_take(const py::object& positions, std::vector<std::string> names, double rate, const std::string& units,
               const py::object& unlabeled, py::object unlabeled_names, long first_frame) {
    auto pos = as_points(positions, 3, 3, "positions", "(frames, markers, 3)");
    if (static_cast<std::size_t>(pos.shape(1)) != names.size())
        throw py::value_error("positions has " + std::to_string(pos.shape(1)) + " marker columns but " +
                              std::to_string(names.size()) + " names were given");
    const std::size_t frames = static_cast<std::size_t>(pos.shape(0));
    Take take(frames, std::move(names), rate, units, first_frame);
    std::copy_n(pos.data(), pos.size(), take.positions_data());
    infinite_as_missing(take.positions());
    for (std::size_t f = 0; f < frames; ++f)
        for (std::size_t mk = 0; mk < take.num_markers(); ++mk)
            if (!take.present(f, mk))
                for (int c = 0; c < 3; ++c) take.positions()[(f * take.num_markers() + mk) * 3 + c] = std::nan("");
    take.mark_present_as_captured();
    if (!unlabeled.is_none()) {
        auto un = as_points(unlabeled, 3, 3, "unlabeled", "(frames, fragments, 3)");
        if (static_cast<std::size_t>(un.shape(0)) != frames)
            throw py::value_error("unlabeled has " + std::to_string(un.shape(0)) + " frames but positions has " +
                                  std::to_string(frames));
        std::vector<std::string> un_names;
        if (unlabeled_names.is_none()) {
            for (py::ssize_t u = 0; u < un.shape(1); ++u) un_names.push_back("*" + std::to_string(u));
        } else {
            un_names = unlabeled_names.cast<std::vector<std::string>>();
        }
        if (static_cast<py::ssize_t>(un_names.size()) != un.shape(1))
            throw py::value_error("unlabeled has " + std::to_string(un.shape(1)) + " fragment columns but " +
                                  std::to_string(un_names.size()) + " unlabeled_names were given");
        std::vector<double> data(un.data(), un.data() + un.size());
        infinite_as_missing(data);
        take.set_unlabeled(data, std::move(un_names));
    } else if (!unlabeled_names.is_none() && py::len(unlabeled_names) > 0) {
        throw py::value_error("unlabeled_names given without unlabeled positions");
    }
    return take;
}

}  // namespace

void bind_take(py::module_& m) {
    m.attr("CAPTURED") = py::int_(static_cast<int>(kCaptured));
    m.attr("LABELED") = py::int_(static_cast<int>(kLabeled));
    m.attr("FILLED") = py::int_(static_cast<int>(kFilled));
    m.attr("FILTERED") = py::int_(static_cast<int>(kFiltered));

    py::class_<Gap>(m, "Gap", "A run of consecutive missing frames of one marker.")
            .def(py::init<>())
            .def_readwrite("marker", &Gap::marker, "Marker index.")
            .def_readwrite("first", &Gap::first, "First missing frame (0-based index).")
            .def_readwrite("length", &Gap::length, "Number of missing frames.")
            .def_readwrite("interior", &Gap::interior, "True when valid samples lie on both sides.")
            .def("__repr__", [](const Gap& g) {
                std::ostringstream s;
                s << "Gap(marker=" << g.marker << ", first=" << g.first << ", length=" << g.length
                  << ", interior=" << (g.interior ? "True" : "False") << ")";
                return s.str();
            });

    py::class_<Take>(m, "Take", R"doc(
A marker capture: frames x markers x 3 float64 positions, NaN where missing.

Parameters
----------
positions : array_like, shape (frames, markers, 3)
names : list of str
    One unique, non-empty name per marker.
rate : float
    Frame rate in Hz.
units : str, default "mm"
    "mm", "cm" or "m".
unlabeled : array_like, shape (frames, fragments, 3), optional
    Unlabeled trajectory fragments, NaN outside each fragment's span.
unlabeled_names : list of str, optional
    Vicon-style names ("*12"); default "*0", "*1", ...
first_frame : int, default 0
    Number of the first frame in the source file.

Raises
------
ValueError
    Wrong shape or dtype, names that do not match the columns, duplicate
    names, a non-positive rate or unknown units.
)doc")
            .def(py::init(&make_take), py::arg("positions"), py::arg("names"), py::arg("rate"), py::arg("units") = "mm",
                 py::arg("unlabeled") = py::none(), py::arg("unlabeled_names") = py::none(), py::arg("first_frame") = 0)
            .def_property(
                    "positions",
                    [](py::object self) {
                        Take& t = self.cast<Take&>();
                        return view(t.positions_data(),
                                    {static_cast<py::ssize_t>(t.num_frames()),
                                     static_cast<py::ssize_t>(t.num_markers()), 3},
                                    self);
                    },
                    [](Take& t, const py::object& value) {
                        auto a = as_points(value, 3, 3, "positions", "(frames, markers, 3)");
                        if (static_cast<std::size_t>(a.shape(0)) != t.num_frames() ||
                            static_cast<std::size_t>(a.shape(1)) != t.num_markers())
                            throw py::value_error("positions must keep the shape (" + std::to_string(t.num_frames()) +
                                                  ", " + std::to_string(t.num_markers()) + ", 3)");
                        std::copy_n(a.data(), a.size(), t.positions_data());
                    },
                    "frames x markers x 3 view of the take's memory (no copy); NaN = missing.")
            .def_property_readonly(
                    "flags",
                    [](py::object self) {
                        Take& t = self.cast<Take&>();
                        return view(
                                t.flags().data(),
                                {static_cast<py::ssize_t>(t.num_frames()), static_cast<py::ssize_t>(t.num_markers())},
                                self);
                    },
                    "frames x markers uint8 provenance bits (CAPTURED, LABELED, FILLED, FILTERED).")
            .def_property_readonly(
                    "unlabeled",
                    [](const Take& t) {
                        // A long take with thousands of fragments would need more than
                        // the machine has: say so instead of letting the OS kill us.
                        const double gb = 24.0 * static_cast<double>(t.num_frames()) *
                                          static_cast<double>(t.num_unlabeled()) / 1e9;
                        if (gb > 4.0) {
                            std::ostringstream msg;
                            msg << "take.unlabeled would be a dense (" << t.num_frames() << ", " << t.num_unlabeled()
                                << ", 3) array of " << std::fixed << std::setprecision(1) << gb
                                << " GB; read the fragments one at a time with take.fragment(i)";
                            throw py::value_error(msg.str());
                        }
                        py::array_t<double> a({static_cast<py::ssize_t>(t.num_frames()),
                                               static_cast<py::ssize_t>(t.num_unlabeled()), py::ssize_t{3}});
                        const std::vector<double> dense = t.unlabeled_dense();
                        std::copy(dense.begin(), dense.end(), a.mutable_data());
                        return a;
                    },
                    "frames x fragments x 3 copy of the unlabeled fragments (NaN outside each fragment's "
                    "span). Each fragment is stored as its own span: for a long take with many fragments, "
                    "read them one at a time with fragment(); past 4 GB this raises ValueError.")
            .def(
                    "fragment",
                    [](const Take& t, std::size_t u) {
                        if (u >= t.num_unlabeled())
                            throw py::index_error("no unlabeled fragment " + std::to_string(u) + " (the take has " +
                                                  std::to_string(t.num_unlabeled()) + ")");
                        const Take::Span sp = t.unlabeled_span(u);
                        py::array_t<double> a({static_cast<py::ssize_t>(sp.length), py::ssize_t{3}});
                        std::copy_n(sp.xyz, 3 * sp.length, a.mutable_data());
                        return py::make_tuple(sp.first, a);
                    },
                    py::arg("index"),
                    R"doc(Unlabeled fragment `index` as (first_frame, positions): its samples from its first
to its last present frame, shape (length, 3), NaN where missing inside the span.)doc")
            .def(
                    "add_fragment",
                    [](Take& t, const std::string& name, std::size_t first, const py::object& positions) {
                        auto a = as_points(positions, 2, 3, "positions", "(length, 3)");
                        std::vector<double> xyz(a.data(), a.data() + a.size());
                        infinite_as_missing(xyz);
                        return t.add_unlabeled(name, first, std::move(xyz));
                    },
                    py::arg("name"), py::arg("first_frame"), py::arg("positions"),
                    R"doc(Appends an unlabeled fragment: `positions` (length, 3) are its samples at frames
first_frame, first_frame + 1, ... (NaN where missing). Returns its index. Raises ValueError
for a duplicate name or a span past the take's last frame.)doc")
            .def_property_readonly(
                    "residuals",
                    [](py::object self) -> py::object {
                        Take& t = self.cast<Take&>();
                        if (!t.has_residuals()) return py::none();
                        return view(
                                t.residuals().data(),
                                {static_cast<py::ssize_t>(t.num_frames()), static_cast<py::ssize_t>(t.num_markers())},
                                self);
                    },
                    "frames x markers residuals from the source (C3D), in the take's units, -1 at gaps; None "
                    "if absent.")
            .def_property_readonly("residual_scale", &Take::residual_scale,
                                   "The step of the residuals as read (a C3D's |POINT:SCALE|, take units); 0 when "
                                   "unknown. A C3D written from the take uses it, so each residual keeps its byte.")
            .def_property_readonly(
                    "camera_masks",
                    [](py::object self) -> py::object {
                        Take& t = self.cast<Take&>();
                        if (!t.has_camera_masks()) return py::none();
                        return view(
                                t.camera_masks().data(),
                                {static_cast<py::ssize_t>(t.num_frames()), static_cast<py::ssize_t>(t.num_markers())},
                                self);
                    },
                    "frames x markers uint8 camera masks from the source (C3D): bit k set when camera k + 1 saw "
                    "the sample (seven cameras), 0 at gaps; None if absent.")
            .def_property_readonly("names", &Take::names)
            .def_property_readonly("unlabeled_names", &Take::unlabeled_names)
            .def_property("rate", &Take::rate, &Take::set_rate, "Frame rate in Hz.")
            .def_property("units", &Take::units, &Take::set_units,
                          "Length units; assigning relabels without scaling (see to_units).")
            .def_property("first_frame", &Take::first_frame, &Take::set_first_frame)
            .def_property_readonly("num_frames", &Take::num_frames)
            .def_property_readonly("num_markers", &Take::num_markers)
            .def_property_readonly("num_unlabeled", &Take::num_unlabeled)
            .def_property_readonly("duration", &Take::duration_s, "Duration in seconds.")
            .def_property_readonly("source_path", &Take::source_path,
                                   "The file this take was read from ('' if built in memory).")
            .def_property_readonly("warnings", &Take::warnings,
                                   "What the reader found unusual and worked around, one line each.")
            .def("marker_index", &Take::marker_index, py::arg("name"),
                 "Index of a marker. Raises ValueError for an unknown name.")
            .def(
                    "__getitem__",
                    [](const Take& t, const py::slice& frames) {
                        py::ssize_t start = 0, stop = 0, step = 0, length = 0;
                        if (!frames.compute(static_cast<py::ssize_t>(t.num_frames()), &start, &stop, &step, &length))
                            throw py::error_already_set();
                        if (step != 1)
                            throw py::value_error("take[a:b] slices frames with step 1 only, got step " +
                                                  std::to_string(step));
                        return t.slice_frames(static_cast<std::size_t>(start),
                                              static_cast<std::size_t>(start + length));
                    },
                    py::arg("frames"),
                    R"doc(take[a:b]: frames a to b - 1 as a new take (indices as in Python, negative ones
from the end; step 1 only). The rate, units, flags, residuals, camera masks and warnings are kept,
first_frame grows by a, and each unlabeled fragment is cut to the range (one with no
sample in it is left out).)doc")
            .def("__getitem__",
                 [](const Take&, const py::object& index) -> Take {
                     throw py::type_error("a Take is sliced by frames, take[a:b], not indexed by " +
                                          std::string(py::str(py::type::of(index).attr("__name__"))) +
                                          "; take.positions[f] is one frame");
                 })
            .def("select", &Take::select_markers, py::arg("names"),
                 R"doc(The markers `names` (a list of str), in that order, as a new take; the unlabeled
fragments and everything else are kept. Raises ValueError naming an unknown or repeated marker.)doc")
            .def("to_units", &Take::to_units, py::arg("units"),
                 "A copy with positions scaled to `units` ('mm', 'cm' or 'm').")
            .def(
                    "copy", [](const Take& t) { return Take(t); }, "A deep copy.")
            .def("__copy__", [](const Take& t) { return Take(t); })
            .def(
                    "__deepcopy__", [](const Take& t, py::dict) { return Take(t); }, py::arg("memo"))
            .def(
                    "gaps", [](const Take& t) { return find_gaps(t); },
                    "Every gap of every marker, in marker then frame order.")
            .def(
                    "frame_cloud",
                    [](const Take& t, std::size_t f, bool unlabeled) {
                        FrameCloud fc = unlabeled ? unlabeled_point_cloud(t, f) : frame_point_cloud(t, f);
                        py::array_t<double> pts({static_cast<py::ssize_t>(fc.cloud->size()), py::ssize_t{3}});
                        auto p = pts.mutable_unchecked<2>();
                        for (std::size_t i = 0; i < fc.cloud->size(); ++i) {
                            p(i, 0) = (*fc.cloud)[i].x;
                            p(i, 1) = (*fc.cloud)[i].y;
                            p(i, 2) = (*fc.cloud)[i].z;
                        }
                        return py::make_tuple(pts, py::array_t<int>(fc.ids.size(), fc.ids.data()));
                    },
                    py::arg("frame"), py::arg("unlabeled") = false,
                    R"doc(The present points of one frame as the PCL cloud sees them.

Returns
-------
points : ndarray, shape (n, 3)
    float32 precision, as stored in pcl::PointXYZ.
ids : ndarray of int, shape (n,)
    The marker (or fragment) index of each point.
)doc")
            .def("__repr__", [](const Take& t) {
                std::ostringstream s;
                s << "Take(frames=" << t.num_frames() << ", markers=" << t.num_markers() << ", rate=" << t.rate()
                  << ", units='" << t.units() << "', unlabeled=" << t.num_unlabeled() << ")";
                return s.str();
            });
}

}  // namespace bindings
}  // namespace facecap_pcl
