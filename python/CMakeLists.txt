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
# The private entry points bound for the tests (detail/labeling.h).
target_include_directories(_core PRIVATE ${PROJECT_SOURCE_DIR}/cpp/src)
target_compile_options(_core PRIVATE -Wall -Wextra
  $<$<BOOL:${FACECAP_WARNINGS_AS_ERRORS}>:-Werror>)
# libezc3d.so ships in the ezc3d wheel, installed beside facecap_pcl.
set_target_properties(_core PROPERTIES
  INSTALL_RPATH "$ORIGIN/../ezc3d"
  BUILD_WITH_INSTALL_RPATH OFF)
install(TARGETS _core LIBRARY DESTINATION facecap_pcl COMPONENT python)
# facecap_pcl._core.__version__: the version this build of the module is.
target_compile_definitions(_core PRIVATE FACECAP_PCL_VERSION="${PROJECT_VERSION}")
# The sample data (the AnimFace takes, the ICT-FaceKit face, their README and
# licences) ships inside the package as facecap_pcl/data/, so that `facecap
# demo` and `facecap animate` work from any folder; data/ stays its one copy
# in the repository.
install(DIRECTORY ${PROJECT_SOURCE_DIR}/data/ DESTINATION facecap_pcl/data COMPONENT python)
