// SPDX-License-Identifier: MIT
// facecap_pcl bindings: NumPy arrays <-> Take buffers.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <string>
#include <vector>

namespace facecap_pcl {
namespace bindings {

namespace py = pybind11;

/// A NumPy view (no copy) of `data`, kept alive by `owner`.
template <typename T>
py::array_t<T> view(T* data, std::vector<py::ssize_t> shape, py::handle owner) {
    std::vector<py::ssize_t> strides(shape.size());
    py::ssize_t s = sizeof(T);
    for (std::size_t i = shape.size(); i-- > 0;) {
        strides[i] = s;
        s *= shape[i];
    }
    return py::array_t<T>(shape, strides, data, owner);
}

/// Checks that `obj` is a real-valued array of `ndim` dimensions whose last
/// dimension is `last` (when last > 0) and returns it as C-order float64.
/// \throws py::value_error naming `what` and the expected layout.
inline py::array_t<double, py::array::c_style | py::array::forcecast> as_points(const py::object& obj, int ndim,
                                                                                py::ssize_t last, const char* what,
                                                                                const char* layout) {
    py::array arr = py::array::ensure(obj);
    if (!arr) throw py::value_error(std::string(what) + " must be an array " + layout);
    const char kind = arr.dtype().kind();
    if (kind != 'f' && kind != 'i' && kind != 'u')
        throw py::value_error(std::string(what) + " must hold real numbers, got dtype " +
                              std::string(py::str(arr.dtype())));
    if (arr.ndim() != ndim || (last > 0 && arr.shape(ndim - 1) != last)) {
        std::string shape = "(";
        for (py::ssize_t i = 0; i < arr.ndim(); ++i) shape += (i ? ", " : "") + std::to_string(arr.shape(i));
        shape += arr.ndim() == 1 ? ",)" : ")";
        throw py::value_error(std::string(what) + " must have shape " + layout + ", got " + shape);
    }
    return py::array_t < double, py::array::c_style | py::array::forcecast > ::ensure(arr);
}

}  // namespace bindings
}  // namespace facecap_pcl
