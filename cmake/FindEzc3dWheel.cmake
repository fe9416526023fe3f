# SPDX-License-Identifier: MIT
# Locate the C++ library shipped inside the ezc3d PyPI wheel and define the
# imported target `ezc3d` with working include directories.
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c
          "import ezc3d, os, sysconfig; print(os.path.dirname(ezc3d.__file__)); print(sysconfig.get_paths()['data'])"
  OUTPUT_VARIABLE _fc_ezc3d_out
  RESULT_VARIABLE _fc_ezc3d_rc
  OUTPUT_STRIP_TRAILING_WHITESPACE)
if(NOT _fc_ezc3d_rc EQUAL 0)
  message(FATAL_ERROR
    "facecap_pcl needs the ezc3d Python wheel (pip install ezc3d==1.7.2) for "
    "its C++ C3D library; ${Python_EXECUTABLE} could not import ezc3d.")
endif()
string(REPLACE "\n" ";" _fc_ezc3d_out "${_fc_ezc3d_out}")
list(GET _fc_ezc3d_out 0 FACECAP_EZC3D_PKG_DIR)
list(GET _fc_ezc3d_out 1 _fc_ezc3d_data)
find_package(ezc3d CONFIG REQUIRED PATHS "${FACECAP_EZC3D_PKG_DIR}/cmake" NO_DEFAULT_PATH)
set(FACECAP_EZC3D_INCLUDE_DIR "${_fc_ezc3d_data}/include")
if(NOT EXISTS "${FACECAP_EZC3D_INCLUDE_DIR}/ezc3d/ezc3d.h")
  message(FATAL_ERROR "ezc3d headers not found under ${FACECAP_EZC3D_INCLUDE_DIR}")
endif()
set_target_properties(ezc3d PROPERTIES INTERFACE_INCLUDE_DIRECTORIES
  "${FACECAP_EZC3D_INCLUDE_DIR};${FACECAP_EZC3D_INCLUDE_DIR}/ezc3d")
message(STATUS "ezc3d (wheel): ${FACECAP_EZC3D_PKG_DIR}")
