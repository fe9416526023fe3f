// SPDX-License-Identifier: MIT
// facecap_pcl (private to the readers and writers in io/): checks and names
// shared by the formats.
#pragma once

#include <cmath>
#include <stdexcept>
#include <string>
#include <string_view>
#include <unordered_set>
#include <vector>

#include "detail/text_table.h"
#include "facecap_pcl/take.h"

namespace facecap_pcl {
namespace io {

/// A sample is three numbers or none: a row that gives only some of a
/// marker's coordinates is malformed (a take has no half-present samples).
/// \throws FormatError "<path>:<line>: ..." naming the marker.
inline void check_whole_sample(const double* xyz, const detail::LineReader& reader,
                               const std::string& marker) {
    const int missing = std::isnan(xyz[0]) + std::isnan(xyz[1]) + std::isnan(xyz[2]);
    if (missing == 1 || missing == 2)
        reader.fail("marker '" + marker + "' has " + std::to_string(3 - missing) +
                    " of its 3 coordinates (give x, y and z, or leave all three empty)");
}

/// The names the writers give the unlabeled fragments: "*<name>", or "*<j>"
/// for an unnamed fragment j, made unique (an unnamed fragment 2 beside one
/// named "*2" becomes "*2_1"), so that the file reads back without a
/// duplicate name.
inline std::vector<std::string> unlabeled_column_names(const Take& take) {
    const auto& src = take.unlabeled_names();
    std::vector<std::string> out(src.size());
    std::unordered_set<std::string> used;
    // Names that are already unlabeled-style keep their name first.
    for (std::size_t j = 0; j < src.size(); ++j)
        if (detail::is_unlabeled_name(src[j]) && used.insert(src[j]).second) out[j] = src[j];
    for (std::size_t j = 0; j < src.size(); ++j) {
        if (!out[j].empty()) continue;
        const std::string base =
                detail::is_unlabeled_name(src[j]) ? src[j]
                                                  : "*" + (src[j].empty() ? std::to_string(j) : src[j]);
        std::string name = base;
        for (int k = 1; !used.insert(name).second; ++k) name = base + "_" + std::to_string(k);
        out[j] = name;
    }
    return out;
}

/// Text writers put names unquoted between separators, so a name holding
/// one of `forbidden` (the separator, line breaks) or spaces at its ends
/// would not read back as the same name.
/// \throws std::invalid_argument naming the file and the name.
inline void check_writable_names(const std::vector<std::string>& names,
                                 const std::string& path, const char* format,
                                 std::string_view forbidden) {
    for (const auto& n : names)
        if (n.find_first_of(forbidden) != std::string::npos || n != detail::trim(n))
            throw std::invalid_argument("cannot write '" + path + "' as " + format +
                                        ": the name '" + n + "' holds a character " + format +
                                        " cannot carry in a name, or spaces at its ends");
}

/// Every format needs at least one frame (the text readers refuse a file
/// without data rows, the C3D reader one without frames).
/// \throws std::invalid_argument naming the file.
inline void check_has_frames(const Take& take, const std::string& path, const char* format) {
    if (take.num_frames() == 0)
        throw std::invalid_argument("cannot write '" + path + "' as " + format +
                                    ": the take has no frames (the file needs at least one)");
}

}  // namespace io
}  // namespace facecap_pcl
