// SPDX-License-Identifier: MIT
// facecap_pcl bindings: io::read / io::write.
#include <pybind11/stl.h>
#include <pybind11/stl/filesystem.h>

#include <cstring>
#include <filesystem>
#include <vector>

#include "bindings.h"
#include "facecap_pcl/io/io.h"

namespace py = pybind11;

namespace facecap_pcl {
namespace bindings {

namespace {

// Messages quote file content; a byte the decoding layer did not see (a C3D
// label in a message) must not turn the error into a UnicodeDecodeError.
py::str message_str(const char* what) {
    PyObject* s = PyUnicode_DecodeUTF8(what, static_cast<Py_ssize_t>(std::strlen(what)), "backslashreplace");
    if (!s) throw py::error_already_set();
    return py::reinterpret_steal<py::str>(s);
}

py::list option_names(const std::vector<io::ReadOption>& options) {
    py::list out;
    for (auto o : options) out.append(io::read_option_name(o));
    return out;
}

// FormatError and IoError with their messages decoded safely; a
// ReadOptionError also carries its parts (problem, options, optional,
// advice), from which the CLI writes its own hint with its flags.
void translate_io_errors(std::exception_ptr p, const py::module_& m) {
    try {
        if (p) std::rethrow_exception(p);
    } catch (const io::ReadOptionError& e) {
        py::object type = m.attr("FormatError");
        py::object err = type(message_str(e.what()));
        err.attr("problem") = message_str(e.problem().c_str());
        err.attr("options") = option_names(e.options());
        err.attr("optional") = option_names(e.optional());
        err.attr("advice") = e.advice() == io::ReadOptionError::Advice::kPass ? "pass" : "leave out";
        PyErr_SetObject(type.ptr(), err.ptr());
    } catch (const FormatError& e) {
        PyErr_SetObject(m.attr("FormatError").ptr(), message_str(e.what()).ptr());
    } catch (const IoError& e) {
        PyErr_SetObject(m.attr("IoError").ptr(), message_str(e.what()).ptr());
    }
}

}  // namespace

void bind_io(py::module_& m) {
    // Registered after module.cpp's register_exception, so tried first.
    py::register_exception_translator(
            [](std::exception_ptr p) { translate_io_errors(p, py::module_::import("facecap_pcl._core")); });
    m.def(
            "_read",
            [](const std::filesystem::path& path, const std::string& format, double rate, const std::string& units,
               const std::vector<std::string>& names, bool computed_points) {
                io::ReadOptions o;
                o.format = format;
                o.rate = rate;
                o.units = units;
                o.names = names;
                o.computed_points = computed_points;
                return io::read(path.string(), o);
            },
            py::arg("path"), py::arg("format") = "", py::arg("rate") = 0.0, py::arg("units") = "",
            py::arg("names") = std::vector<std::string>{}, py::arg("computed_points") = false,
            py::call_guard<py::gil_scoped_release>(), "Low-level reader; use facecap_pcl.read.");
    m.def(
            "_write",
            [](const Take& take, const std::filesystem::path& path, const std::string& format) {
                io::WriteOptions o;
                o.format = format;
                io::write(take, path.string(), o);
            },
            py::arg("take"), py::arg("path"), py::arg("format") = "", py::call_guard<py::gil_scoped_release>(),
            "Low-level writer; use facecap_pcl.write.");
    m.def(
            "detect_format", [](const std::filesystem::path& path) { return io::detect_format(path.string()); },
            py::arg("path"), "The format of a file: 'c3d', 'trc', 'csv', 'vicon_csv', 'optitrack_csv' or 'qtm_tsv'.");
}

}  // namespace bindings
}  // namespace facecap_pcl
