# SPDX-License-Identifier: MIT
# facecap_pcl: libFuzzer targets for the take readers (C3D, TRC, CSV, Vicon
# CSV, Motive CSV, QTM TSV, headerless CSV). A project of its own, built with
# clang by tools/fuzz.sh:
#
#   cmake -S fuzz -B build/fuzz -G Ninja -DCMAKE_CXX_COMPILER=clang++-14 \
#         -DFACECAP_FUZZ_EZC3D_SOURCE=<unpacked ezc3d sdist>
#
# Only what the readers need is compiled (take, io, the text/builder helpers),
# with -fsanitize=fuzzer-no-link,address,undefined. With
# FACECAP_FUZZ_EZC3D_SOURCE, ezc3d is compiled from its source with the same
# instrumentation, so that coverage guides the fuzzer into its parser and ASan
# sees its memory accesses; without it the wheel's libezc3d.so is linked
# (uninstrumented: crashes are still caught, overflows inside it are not).
cmake_minimum_required(VERSION 3.18)
project(facecap_pcl_fuzz LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "the fuzz targets need clang (-fsanitize=fuzzer); "
                      "configure with -DCMAKE_CXX_COMPILER=clang++-14")
endif()
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

set(FACECAP_FUZZ_EZC3D_SOURCE "" CACHE PATH
    "unpacked ezc3d source (sdist) to compile instrumented; empty: the wheel's library")
set(FACECAP_ROOT ${CMAKE_CURRENT_SOURCE_DIR}/..)
set(FACECAP_SAN -fsanitize=address,undefined -fno-sanitize-recover=undefined
                -fno-omit-frame-pointer)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)

if(FACECAP_FUZZ_EZC3D_SOURCE)
  set(_ez ${FACECAP_FUZZ_EZC3D_SOURCE})
  if(NOT EXISTS ${_ez}/src/ezc3d.cpp)
    message(FATAL_ERROR "no ezc3d source at ${_ez}")
  endif()
  file(GLOB _ez_src ${_ez}/src/*.cpp ${_ez}/src/math/*.cpp ${_ez}/src/modules/*.cpp)
  # ezc3dConfig.h as ezc3d's own CMake writes it for a static library.
  set(EZC3D_VERSION_MAJOR 0)
  set(EZC3D_VERSION_MINOR 0)
  set(EZC3D_VERSION_PATCH 0)
  if(_ez MATCHES "ezc3d-([0-9]+)\\.([0-9]+)\\.([0-9]+)")
    set(EZC3D_VERSION_MAJOR ${CMAKE_MATCH_1})
    set(EZC3D_VERSION_MINOR ${CMAKE_MATCH_2})
    set(EZC3D_VERSION_PATCH ${CMAKE_MATCH_3})
  endif()
  set(USE_MATRIX_FAST_ACCESSOR ON)
  configure_file(${_ez}/include/ezc3d/ezc3dConfig.h.in
                 ${CMAKE_CURRENT_BINARY_DIR}/ezc3d_config/ezc3d/ezc3dConfig.h)
  add_library(ezc3d STATIC ${_ez_src})
  target_include_directories(ezc3d SYSTEM PUBLIC
    ${_ez}/include ${_ez}/include/ezc3d
    ${CMAKE_CURRENT_BINARY_DIR}/ezc3d_config ${CMAKE_CURRENT_BINARY_DIR}/ezc3d_config/ezc3d)
  target_compile_options(ezc3d PRIVATE -fsanitize=fuzzer-no-link ${FACECAP_SAN} -w)
  message(STATUS "ezc3d: compiled from ${_ez} (instrumented)")
else()
  find_package(Python 3.8 REQUIRED COMPONENTS Interpreter)
  include(${FACECAP_ROOT}/cmake/FindEzc3dWheel.cmake)
  message(STATUS "ezc3d: the wheel's shared library (not instrumented)")
endif()

# The reader code, compiled from the library's own sources.
add_library(facecap_io STATIC
  ${FACECAP_ROOT}/cpp/src/take.cpp
  ${FACECAP_ROOT}/cpp/src/errors.cpp
  ${FACECAP_ROOT}/cpp/src/io/io.cpp
  ${FACECAP_ROOT}/cpp/src/io/c3d.cpp
  ${FACECAP_ROOT}/cpp/src/io/c3d_flags.cpp
  ${FACECAP_ROOT}/cpp/src/io/csv.cpp
  ${FACECAP_ROOT}/cpp/src/io/trc.cpp
  ${FACECAP_ROOT}/cpp/src/io/vicon_csv.cpp
  ${FACECAP_ROOT}/cpp/src/io/optitrack_csv.cpp
  ${FACECAP_ROOT}/cpp/src/io/qtm_tsv.cpp
  ${FACECAP_ROOT}/cpp/src/detail/text_table.cpp
  ${FACECAP_ROOT}/cpp/src/detail/text_encoding.cpp
  ${FACECAP_ROOT}/cpp/src/detail/atomic_file.cpp
  ${FACECAP_ROOT}/cpp/src/detail/take_builder.cpp
  ${FACECAP_ROOT}/cpp/src/detail/memory.cpp)
target_include_directories(facecap_io
  PUBLIC ${FACECAP_ROOT}/cpp/include
  PRIVATE ${FACECAP_ROOT}/cpp/src)
# The harness checks names with the decoding layer's UTF-8 test.
target_include_directories(facecap_io INTERFACE ${FACECAP_ROOT}/cpp/src)
target_link_libraries(facecap_io PUBLIC Eigen3::Eigen ezc3d)
target_compile_options(facecap_io PRIVATE -fsanitize=fuzzer-no-link ${FACECAP_SAN}
                       -Wall -Wextra)

foreach(reader c3d trc csv vicon_csv optitrack_csv qtm_tsv headerless_csv)
  add_executable(fuzz_${reader} fuzz_${reader}.cpp)
  target_link_libraries(fuzz_${reader} PRIVATE facecap_io)
  target_compile_options(fuzz_${reader} PRIVATE -fsanitize=fuzzer ${FACECAP_SAN}
                         -Wall -Wextra)
  target_link_options(fuzz_${reader} PRIVATE -fsanitize=fuzzer ${FACECAP_SAN})
  if(FACECAP_EZC3D_PKG_DIR)
    set_target_properties(fuzz_${reader} PROPERTIES BUILD_RPATH "${FACECAP_EZC3D_PKG_DIR}")
  endif()
endforeach()
