// SPDX-License-Identifier: MIT
// facecap_pcl bindings: helpers for options/report types.
#pragma once

#include <pybind11/functional.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "facecap_pcl/local_coords.h"
#include "facecap_pcl/progress.h"

#include <cctype>
#include <sstream>
#include <string>
#include <vector>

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

/// Binds `Enum` as the Python enum `name`, with a member per documented
/// name (`names`, each mapped to its value by `parse`), upper-cased as the
/// other enums' members are ("pca_global": PCA_GLOBAL), and the tuple of
/// the names as the module attribute `names_attr`.
template <class Enum>
void bind_named_enum(py::module_& m, const char* name, const char* names_attr, const std::vector<std::string>& names,
                     Enum (*parse)(const std::string&), const char* doc) {
    py::enum_<Enum> e(m, name, doc);
    for (const std::string& n : names) {
        std::string member = n;
        for (char& c : member) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
        e.value(member.c_str(), parse(n), ("'" + n + "'").c_str());
    }
    m.attr(names_attr) = py::tuple(py::cast(names));
}

/// The name of `value`, an `Enum` member or a name (str), as given.
template <class Enum>
std::string enum_value_name(const py::object& value) {
    if (py::isinstance<Enum>(value)) return to_string(value.cast<Enum>());
    if (py::isinstance<py::str>(value)) return value.cast<std::string>();
    const std::string enum_name = py::str(py::type::of(py::cast(Enum{})).attr("__name__"));
    throw py::type_error("expected a " + enum_name + " or its name, not " +
                         std::string(py::str(py::type::of(value).attr("__name__"))));
}

/// enum_value_name, checked: a name that `parse` refuses raises ValueError
/// naming the ones it takes ("" too, unless `empty_ok`).
template <class Enum>
std::string checked_value_name(const py::object& value, Enum (*parse)(const std::string&), bool empty_ok = false) {
    std::string s = enum_value_name<Enum>(value);
    if (!(empty_ok && s.empty())) parse(s);
    return s;
}

/// Binds the option `field`, the name of an `Enum` value, as a property that
/// reads the name and takes either the name or the enum member. A name that
/// `parse` refuses raises ValueError where it is set, naming the ones it
/// takes; with `empty_ok`, "" (the method's own choice) is taken too.
template <class Options, class Enum>
void def_named_option(py::class_<Options>& cls, const char* name, std::string Options::* field,
                      Enum (*parse)(const std::string&), const char* doc, bool empty_ok = false) {
    cls.def_property(
            name, [field](const Options& o) { return o.*field; },
            [field, parse, empty_ok](Options& o, const py::object& value) {
                o.*field = checked_value_name(value, parse, empty_ok);
            },
            doc);
}

/// The frame_method and weighting options that every neighbour-based stage
/// has, as named options. With `own_default`, '' leaves each to the method.
template <typename Options>
void def_neighbor_options(py::class_<Options>& cls, bool own_default = false) {
    def_named_option(cls, "frame_method", &Options::frame_method, &parse_frame_method,
                     own_default ? "'' (the method's own), or a FrameMethod or its name: 'fit' or 'lipman'."
                                 : "A FrameMethod or its name: 'fit' or 'lipman'.",
                     own_default);
    def_named_option(cls, "weighting", &Options::weighting, &parse_weighting,
                     own_default ? "'' (the method's own), or a NeighborWeighting or its name: 'uniform' or 'residual'."
                                 : "A NeighborWeighting or its name: 'uniform' or 'residual'.",
                     own_default);
}

/// The report's to_dict() (plain data, NaN as None) and to_json(**kwargs),
/// both from facecap_pcl.report, so that every report serializes the same way.
template <typename T>
void def_serialization(py::class_<T>& cls) {
    cls.def(
               "to_dict",
               [](const py::object& self) { return py::module_::import("facecap_pcl.report").attr("to_dict")(self); },
               "The report as plain data (dicts, lists, numbers, strings; NaN as None).")
            .def(
                    "to_json",
                    [](const py::object& self, const py::kwargs& kwargs) {
                        return py::module_::import("facecap_pcl.report").attr("to_json")(self, **kwargs);
                    },
                    "The report as JSON text (keywords go to json.dumps; indent=2 by default).");
}

/// A __repr__ listing the given fields: "Name(a=1, b='x')".
inline std::string repr_fields(const py::object& obj, const char* name, std::initializer_list<const char*> fields) {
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
