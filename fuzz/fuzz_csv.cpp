// SPDX-License-Identifier: MIT
// facecap_pcl fuzzing: the CSV reader (format detected from the first line, as
// io::read does for .csv, so Vicon exports are reached too).
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    return facecap_fuzz::run_reader(data, size, "", ".csv");
}
