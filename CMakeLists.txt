# SPDX-License-Identifier: MIT
# facecap_pcl: noise-robust facial marker cleaning in local coordinates.
cmake_minimum_required(VERSION 3.18)
# C is enabled on purpose: PCL's VTK-dependent CMake files need MPI::MPI_C
# (see BUILD-NOTES); asking for C costs nothing.
project(facecap_pcl VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(FACECAP_BUILD_PYTHON "Build the pybind11 module facecap_pcl._core" ${SKBUILD})
option(FACECAP_BUILD_TESTS "Build the GoogleTest suite (run by ctest)" OFF)
option(FACECAP_WARNINGS_AS_ERRORS "Treat compiler warnings as errors" OFF)
option(FACECAP_COUNT_FITS "Profiling only: count the rotation fits (tools/perf/clean_stages reports them)" OFF)
set(FACECAP_SANITIZE "" CACHE STRING
  "Sanitizers for every target, e.g. address,undefined (a separate build folder; see tools/run_tests.sh)")
if(FACECAP_SANITIZE)
  # -fno-sanitize-recover: a UBSan report fails the test instead of scrolling by.
  add_compile_options(-fsanitize=${FACECAP_SANITIZE} -fno-sanitize-recover=all -fno-omit-frame-pointer)
  add_link_options(-fsanitize=${FACECAP_SANITIZE})
endif()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(PCL 1.12 REQUIRED COMPONENTS common kdtree search)
find_package(Qhull CONFIG REQUIRED)  # Delaunay of the marker reference pose
find_package(Ceres 2.1 REQUIRED)      # the quadratic stage of surface deformation
find_package(OpenMP REQUIRED COMPONENTS CXX)  # threads across gaps and frames

# ezc3d's C++ library comes with its PyPI wheel (BUILD-NOTES): ask the Python
# interpreter where it lives and fix the wheel's broken include path.
find_package(Python 3.8 REQUIRED COMPONENTS Interpreter)
include(cmake/FindEzc3dWheel.cmake)

add_subdirectory(cpp)

if(FACECAP_BUILD_PYTHON)
  add_subdirectory(python)
endif()

if(FACECAP_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests/cpp)
  add_subdirectory(tools/perf)
endif()
