# SPDX-License-Identifier: MIT
add_library(facecap_pcl STATIC
  src/take.cpp
  src/errors.cpp
  src/point_cloud.cpp
  src/marker_mesh.cpp
  src/reference_pose.cpp
  src/local_coords.cpp
  src/gap_filling.cpp
  src/fill_models.cpp
  src/denoising.cpp
  src/butterworth.cpp
  src/labeling.cpp
  src/labeling_rounds.cpp
  src/labeling_swaps.cpp
  src/pipeline.cpp
  src/rigid_fit.cpp
  src/deformation.cpp
  src/face_model.cpp
  src/face_registration.cpp
  src/online.cpp
  src/io/io.cpp
  src/io/c3d.cpp
  src/io/c3d_flags.cpp
  src/io/csv.cpp
  src/io/trc.cpp
  src/io/vicon_csv.cpp
  src/io/optitrack_csv.cpp
  src/io/qtm_tsv.cpp
  src/detail/text_table.cpp
  src/detail/text_encoding.cpp
  src/detail/atomic_file.cpp
  src/detail/take_builder.cpp
  src/detail/kdtree.cpp
  src/detail/memory.cpp
)
add_library(facecap_pcl::facecap_pcl ALIAS facecap_pcl)
target_include_directories(facecap_pcl
  PUBLIC
    $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
    $<INSTALL_INTERFACE:include>
  PRIVATE
    ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_include_directories(facecap_pcl SYSTEM PUBLIC ${PCL_INCLUDE_DIRS})
target_link_libraries(facecap_pcl PUBLIC Eigen3::Eigen ${PCL_LIBRARIES} PRIVATE ezc3d Qhull::qhull_r Ceres::ceres OpenMP::OpenMP_CXX)
target_compile_features(facecap_pcl PUBLIC cxx_std_17)
# Threads come from our own OpenMP loops over gaps, frames and markers; Eigen's
# nested parallel products would only spin on the same cores.
target_compile_definitions(facecap_pcl PRIVATE EIGEN_DONT_PARALLELIZE $<$<BOOL:${FACECAP_COUNT_FITS}>:FACECAP_COUNT_FITS>)
target_compile_options(facecap_pcl PRIVATE -Wall -Wextra -Wpedantic
  $<$<BOOL:${FACECAP_WARNINGS_AS_ERRORS}>:-Werror>)
# FLANN opens an OpenMP parallel region for every query; its k-d tree is
# built without OpenMP (src/detail/kdtree.h), where those pragmas mean nothing.
set_source_files_properties(src/detail/kdtree.cpp PROPERTIES COMPILE_OPTIONS "-fno-openmp;-Wno-unknown-pragmas")
# The batched rotation fits (detail::fit_rotations) run four fits side by
# side; sqrt without errno lets the compiler keep them in SIMD registers.
# errno is all it changes: the results are the same IEEE operations. Those
# vectors never cross a call (qcp_fast is inlined), so GCC's note on the
# ABI of 32-byte vector arguments does not apply.
set_source_files_properties(src/local_coords.cpp PROPERTIES COMPILE_OPTIONS "-fno-math-errno;-Wno-psabi")
# The spike test's sliding windows (window_medians) move values four at a
# time in the same 32-byte vectors, which never cross a call either.
set_source_files_properties(src/denoising.cpp PROPERTIES COMPILE_OPTIONS "-Wno-psabi")
# The wheel's libezc3d.so is found next to the Python package at run time.
set(FACECAP_EZC3D_PKG_DIR "${FACECAP_EZC3D_PKG_DIR}" PARENT_SCOPE)

# --- the installed CMake package: find_package(facecap_pcl) ---------------------
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
install(TARGETS facecap_pcl EXPORT facecap_pclTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT devel
  INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(DIRECTORY include/facecap_pcl DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} COMPONENT devel)
set(FACECAP_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/facecap_pcl)
install(EXPORT facecap_pclTargets NAMESPACE facecap_pcl:: DESTINATION ${FACECAP_CMAKE_DIR} COMPONENT devel)
configure_package_config_file(${PROJECT_SOURCE_DIR}/cmake/facecap_pclConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/facecap_pclConfig.cmake INSTALL_DESTINATION ${FACECAP_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/facecap_pclConfigVersion.cmake
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/facecap_pclConfig.cmake
  ${CMAKE_CURRENT_BINARY_DIR}/facecap_pclConfigVersion.cmake
  ${PROJECT_SOURCE_DIR}/cmake/FindEzc3dWheel.cmake
  DESTINATION ${FACECAP_CMAKE_DIR} COMPONENT devel)
