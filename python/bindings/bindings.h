// SPDX-License-Identifier: MIT
// facecap_pcl bindings: one bind_<x> function per public header.
#pragma once

#include <pybind11/pybind11.h>

namespace facecap_pcl {
namespace bindings {

void bind_take(pybind11::module_& m);
void bind_io(pybind11::module_& m);
void bind_marker_mesh(pybind11::module_& m);
void bind_gap_filling(pybind11::module_& m);
void bind_denoising(pybind11::module_& m);
void bind_labeling(pybind11::module_& m);
void bind_deformation(pybind11::module_& m);
void bind_face_model(pybind11::module_& m);
void bind_online(pybind11::module_& m);

}  // namespace bindings
}  // namespace facecap_pcl
