// SPDX-License-Identifier: MIT
// facecap_pcl (private to the readers and writers in io/): checks and names
// shared by the formats.
#pragma once

#include <cctype>
#include <cmath>
#include <stdexcept>
#include <string>
#include <string_view>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include "detail/text_encoding.h"
#include "detail/text_table.h"
#include "facecap_pcl/take.h"

namespace facecap_pcl {
namespace io {

/// A sample is three numbers or none: a row that gives only some of a
/// marker's coordinates is malformed (a take has no half-present samples).
/// \throws FormatError "<path>:<line>: ..." naming the marker.
inline void check_whole_sample(const double* xyz, const detail::LineReader& reader, const std::string& marker) {
    const int missing = std::isnan(xyz[0]) + std::isnan(xyz[1]) + std::isnan(xyz[2]);
    if (missing == 1 || missing == 2)
        reader.fail("marker '" + marker + "' has " + std::to_string(3 - missing) +
                    " of its 3 coordinates (give x, y and z, or leave all three empty)");
}

/// `s` with ASCII letters in lower case.
inline std::string ascii_lower(std::string s) {
    for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    return s;
}

/// The rate implied by a time column. Frames are consecutive (the readers
/// check), so the whole span gives the step with the least rounding; the
/// result is snapped to 0.001 Hz so that times printed to 6 decimals at 60 Hz
/// give exactly 60. 0 when the times give no rate.
inline double rate_from_times(const std::vector<double>& t) {
    if (t.size() < 2 || !std::isfinite(t.front()) || !std::isfinite(t.back())) return 0.0;
    const double span = t.back() - t.front();
    if (!(span > 0.0)) return 0.0;
    return std::round(1e3 * static_cast<double>(t.size() - 1) / span) / 1e3;
}

/// Where the coordinates of `markers` markers start in a row of `fields`
/// numbers that no column header describes: 0 (x,y,z each) or 2 (frame and
/// time first).
/// \throws FormatError "<path>:<line>: ..." when the count fits neither.
inline std::size_t coordinate_offset(std::size_t fields, std::size_t markers, const detail::LineReader& reader) {
    if (fields == 3 * markers) return 0;
    if (fields == 3 * markers + 2) return 2;
    reader.fail("the first row has " + std::to_string(fields) + " fields, but " + std::to_string(markers) +
                " markers need " + std::to_string(3 * markers) + " (x,y,z each) or " + std::to_string(3 * markers + 2) +
                " (frame and time first)");
}

/// The frame column of a text format: numbers go up by one from row to row,
/// and the first one is the take's first frame.
class FrameNumbers {
public:
    /// `unnumbered_first`: the first frame of a file without a frame column.
    explicit FrameNumbers(long unnumbered_first = 0) : first_(unnumbered_first) {}
    /// The frame number of the next row (parsed from `cell`, the column
    /// named `column`). \throws FormatError when it does not follow the last.
    void add(std::string_view cell, const detail::LineReader& reader, const char* column) {
        const long frame = detail::parse_integer(cell, reader, 0, column);
        if (count_ == 0)
            first_ = frame;
        else if (frame != last_ + 1)
            reader.fail("frame " + std::to_string(frame) + " follows frame " + std::to_string(last_) +
                        " (frames must be consecutive)");
        last_ = frame;
        ++count_;
    }
    long first() const { return first_; }

private:
    long first_ = 0, last_ = 0;
    std::size_t count_ = 0;
};

/// A header's frame count (`key`, e.g. NumFrames; < 0: absent) must match the
/// rows read: a shorter file was cut off.
/// \throws FormatError naming the file.
inline void check_frame_count(const std::string& path, const char* key, long declared, std::size_t rows) {
    if (declared >= 0 && static_cast<std::size_t>(declared) != rows)
        throw FormatError(path + ": " + key + " says " + std::to_string(declared) + " but " + std::to_string(rows) +
                          " data rows follow (truncated file?)");
}

/// Hands what the line reader worked around (a file read as Windows-1252)
/// on to the take's warnings.
inline void add_reader_warnings(Take& take, const detail::LineReader& reader) {
    for (const auto& w : reader.warnings()) take.add_warning(w);
}

/// Exporters write "Subject:Marker"; the take keeps "Marker", unless that
/// makes two names equal (two subjects with a marker of one name), where
/// both keep the full label.
inline std::vector<std::string> without_subject_prefixes(const std::vector<std::string>& full) {
    std::vector<std::string> names;
    std::unordered_map<std::string, int> count;
    for (const auto& f : full) {
        const std::size_t colon = f.rfind(':');
        names.emplace_back(colon == std::string::npos ? std::string_view(f)
                                                      : detail::trim(std::string_view(f).substr(colon + 1)));
        ++count[names.back()];
    }
    for (std::size_t i = 0; i < names.size(); ++i)
        if (count[names[i]] > 1) names[i] = full[i];
    return names;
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
                detail::is_unlabeled_name(src[j]) ? src[j] : "*" + (src[j].empty() ? std::to_string(j) : src[j]);
        std::string name = base;
        for (int k = 1; !used.insert(name).second; ++k) name = base + "_" + std::to_string(k);
        out[j] = name;
    }
    return out;
}

/// Text writers put names unquoted between separators, so a name holding
/// one of `forbidden` (the separator, line breaks) or spaces at its ends
/// would not read back as the same name; nor, in a text file (`text`), one
/// with a control character, which the text readers take for binary data.
/// \throws std::invalid_argument naming the file and the name.
inline void check_writable_names(const std::vector<std::string>& names, const std::string& path, const char* format,
                                 std::string_view forbidden, bool text = true) {
    for (const auto& n : names)
        if (n.find_first_of(forbidden) != std::string::npos || n != detail::trim(n) ||
            (text && detail::find_non_text_byte(n, false) != std::string_view::npos))
            throw std::invalid_argument("cannot write '" + path + "' as " + format + ": the name '" + n +
                                        "' holds a character " + format +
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
