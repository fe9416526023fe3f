# SPDX-License-Identifier: MIT
# The examples, built against an installed facecap_pcl:
#   cmake -S examples -B build/examples -DCMAKE_PREFIX_PATH=<prefix> -DPython_EXECUTABLE=.venv/bin/python
cmake_minimum_required(VERSION 3.18)
project(facecap_pcl_examples LANGUAGES C CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
find_package(facecap_pcl 0.1 REQUIRED)

foreach(example offline_clean streaming)
  add_executable(${example} ${example}.cpp)
  target_link_libraries(${example} PRIVATE facecap_pcl::facecap_pcl)
  target_compile_options(${example} PRIVATE -Wall -Wextra -Werror)
  set_target_properties(${example} PROPERTIES BUILD_RPATH "${FACECAP_EZC3D_PKG_DIR}")
endforeach()
