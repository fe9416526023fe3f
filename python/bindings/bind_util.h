// SPDX-License-Identifier: MIT
// facecap_pcl bindings: helpers for options/report types.
#pragma once

#include <pybind11/functional.h>
#include <pybind11/pybind11.h>

#include "facecap_pcl/progress.h"

#include <sstream>
#include <string>

namespace facecap_pcl {
namespace bindings {

namespace py = pybind11;

/// `value` with each keyword setting the field of that name; an unknown
/// keyword is a TypeError.
template <typename T>
T with_kwargs(T value, const py::kwargs& kwargs) {
    py::object obj = py::cast(value);
    for (auto item : kwargs) {
        const std::string key = py::str(item.first);
        if (!py::hasattr(obj, key.c_str()) || key.rfind("_", 0) == 0)
            throw py::type_error("unknown option '" + key + "'");
        obj.attr(key.c_str()) = item.second;
    }
    return obj.cast<T>();
}

/// Options(**kwargs): each keyword sets the field of that name.
template <typename T>
void def_kwargs_init(py::class_<T>& cls) {
    cls.def(py::init([](const py::kwargs& kwargs) { return with_kwargs(T(), kwargs); }),
            "Every field can be given as a keyword argument.");
}

/// A __repr__ listing the given fields: "Name(a=1, b='x')".
inline std::string repr_fields(const py::object& obj, const char* name,
                               std::initializer_list<const char*> fields) {
    std::ostringstream s;
    s << name << "(";
    bool first = true;
    for (const char* f : fields) {
        s << (first ? "" : ", ") << f << "=" << std::string(py::repr(obj.attr(f)));
        first = false;
    }
    s << ")";
    return s.str();
}

/// A ProgressFn calling the Python callable `progress(stage, fraction)` with
/// the GIL held (empty for None). An exception in it is reported, not raised.
inline ProgressFn python_progress(const py::object& progress) {
    if (progress.is_none()) return {};
    return [progress](const std::string& stage, double fraction) {
        py::gil_scoped_acquire gil;
        try {
            progress(stage, fraction);
        } catch (py::error_already_set& e) {
            e.discard_as_unraisable("facecap_pcl progress callback");
        }
    };
}

}  // namespace bindings
}  // namespace facecap_pcl
