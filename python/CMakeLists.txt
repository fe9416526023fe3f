# SPDX-License-Identifier: MIT
set(PYBIND11_FINDPYTHON ON)
find_package(Python 3.8 REQUIRED COMPONENTS Interpreter Development.Module)
find_package(pybind11 CONFIG REQUIRED)

pybind11_add_module(_core
  bindings/module.cpp
  bindings/bind_take.cpp
  bindings/bind_io.cpp
  bindings/bind_marker_mesh.cpp
  bindings/bind_gap_filling.cpp
  bindings/bind_denoising.cpp
  bindings/bind_labeling.cpp
  bindings/bind_deformation.cpp
  bindings/bind_face_model.cpp
  bindings/bind_online.cpp
)
target_link_libraries(_core PRIVATE facecap_pcl::facecap_pcl ezc3d)
target_compile_options(_core PRIVATE -Wall -Wextra
  $<$<BOOL:${FACECAP_WARNINGS_AS_ERRORS}>:-Werror>)
# libezc3d.so ships in the ezc3d wheel, installed beside facecap_pcl.
set_target_properties(_core PROPERTIES
  INSTALL_RPATH "$ORIGIN/../ezc3d"
  BUILD_WITH_INSTALL_RPATH OFF)
install(TARGETS _core LIBRARY DESTINATION facecap_pcl COMPONENT python)
