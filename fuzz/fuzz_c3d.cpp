// SPDX-License-Identifier: MIT
// facecap_pcl fuzzing: the C3D reader (through ezc3d).
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    return facecap_fuzz::run_reader(data, size, "c3d", ".c3d");
}
