# SPDX-License-Identifier: MIT
find_package(GTest CONFIG REQUIRED)
include(GoogleTest)

add_executable(facecap_tests
  test_take.cpp
  test_io.cpp
  test_io_fuzz_regressions.cpp
  test_io_readers.cpp
  test_c3d_blocks.cpp
  test_c3d_provenance.cpp
  test_marker_mesh.cpp
  test_local_coords.cpp
  test_rigid_fit.cpp
  test_gap_filling.cpp
  test_fill_models.cpp
  test_denoising.cpp
  test_labeling.cpp
  test_frame_memo.cpp
  test_pipeline.cpp
  test_deformation.cpp
  test_face_model.cpp
  test_online.cpp
)
target_link_libraries(facecap_tests PRIVATE facecap_pcl::facecap_pcl ezc3d GTest::gtest_main)
# The private headers the tests reach into (io/c3d_private.h).
target_include_directories(facecap_tests PRIVATE ${PROJECT_SOURCE_DIR}/cpp/src)
target_compile_options(facecap_tests PRIVATE -Wall -Wextra
  $<$<BOOL:${FACECAP_WARNINGS_AS_ERRORS}>:-Werror>)
target_compile_definitions(facecap_tests PRIVATE
  FACECAP_DATA_DIR="${PROJECT_SOURCE_DIR}/data"
  FACECAP_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared")
set_target_properties(facecap_tests PROPERTIES BUILD_RPATH "${FACECAP_EZC3D_PKG_DIR}")
gtest_discover_tests(facecap_tests DISCOVERY_TIMEOUT 60)
