# SPDX-License-Identifier: MIT
# Profiling tools (docs/performance.md), built with the tests; never run by
# them: their numbers are timings.
foreach(tool clean_stages fit_cost)
  add_executable(facecap_${tool} ${tool}.cpp)
  target_link_libraries(facecap_${tool} PRIVATE facecap_pcl::facecap_pcl)
  # fit_cost times the private batched fits (detail/rotations.h).
  target_include_directories(facecap_${tool} PRIVATE ${PROJECT_SOURCE_DIR}/cpp/src)
  target_compile_options(facecap_${tool} PRIVATE -Wall -Wextra
    $<$<BOOL:${FACECAP_WARNINGS_AS_ERRORS}>:-Werror>)
  set_target_properties(facecap_${tool} PROPERTIES BUILD_RPATH "${FACECAP_EZC3D_PKG_DIR}")
endforeach()
