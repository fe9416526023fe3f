// SPDX-License-Identifier: MIT
// facecap_pcl: Qualisys QTM TSV exports of 3D data (read only), as "Motion
// data (.tsv)" of the QTM manual (docs.qualisys.com/qtm/content/
// processing_measurement/motion_data_tsv.htm) describes them:
//
//   NO_OF_FRAMES<TAB>720               <- "KEY<TAB>value" lines, in any order
//   NO_OF_CAMERAS<TAB>7
//   NO_OF_MARKERS<TAB>2
//   FREQUENCY<TAB>120
//   NO_OF_ANALOG<TAB>0 ... DESCRIPTION, TIME_STAMP, EVENT (any number)
//   DATA_INCLUDED<TAB>3D
//   MARKER_NAMES<TAB>Chin<TAB>Nose
//   TRAJECTORY_TYPES<TAB>Measured<TAB>Measured    <- newer versions
//   Frame<TAB>Time<TAB>Chin X<TAB>Chin Y<TAB>Chin Z<TAB>Nose X ...  <- optional
//   1<TAB>0.00000<TAB>1501.102<TAB>...
//
// Without the column-header row a data row is x,y,z per marker, or frame,
// time and then those (the count of fields tells). QTM writes a missing
// sample as empty fields or as 0.000 in all three (its "null data" choice):
// both read as missing. Coordinates are in millimetres, QTM's unit; frames
// are numbered from 1 when the file gives no Frame column.
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <map>

#include "detail/take_builder.h"
#include "detail/text_table.h"
#include "facecap_pcl/io/io.h"
#include "io_private.h"

namespace facecap_pcl {
namespace io {
namespace {

struct QtmHeader {
    std::map<std::string, std::string> keys;  // first value of each key
    std::vector<std::string> marker_names;
    bool has_marker_names = false;
};

// A header key: upper-case letters, digits and '_', starting with a letter.
bool is_header_key(std::string_view cell) {
    if (cell.empty() || !std::isupper(static_cast<unsigned char>(cell[0]))) return false;
    for (char c : cell)
        if (!(std::isupper(static_cast<unsigned char>(c)) || std::isdigit(static_cast<unsigned char>(c)) || c == '_'))
            return false;
    return true;
}

QtmHeader read_header(detail::LineReader& reader) {
    QtmHeader h;
    std::string_view line;
    std::vector<std::string_view> cells;
    while (reader.next(line)) {
        if (detail::trim(line).empty()) continue;
        detail::split(line, '\t', cells);
        const std::string_view key = detail::trim(cells[0]);
        if (!is_header_key(key)) {
            reader.unread();
            break;
        }
        if (key == "MARKER_NAMES") {
            h.has_marker_names = true;
            for (std::size_t c = 1; c < cells.size(); ++c) h.marker_names.emplace_back(detail::trim(cells[c]));
            while (!h.marker_names.empty() && h.marker_names.back().empty()) h.marker_names.pop_back();
        } else if (cells.size() > 1) {
            h.keys.emplace(std::string(key), std::string(detail::trim(cells[1])));
        }
    }
    if (h.keys.empty() && !h.has_marker_names)
        throw FormatError(reader.path() + ": not a QTM TSV export (no 'NO_OF_FRAMES<TAB>...' header lines)");
    const auto data = h.keys.find("DATA_INCLUDED");
    if (data != h.keys.end() && data->second != "3D")
        throw FormatError(reader.path() + ": DATA_INCLUDED is '" + data->second +
                          "': only 3D marker data (a QTM 3D export) can be read");
    if (!h.has_marker_names || h.marker_names.empty())
        throw FormatError(reader.path() + ": no MARKER_NAMES line (the header must name the trajectories)");
    return h;
}

// A header count such as NO_OF_FRAMES; -1 when absent.
long header_count(const QtmHeader& h, const char* key, const std::string& path) {
    const auto it = h.keys.find(key);
    if (it == h.keys.end()) return -1;
    char* end = nullptr;
    const long v = std::strtol(it->second.c_str(), &end, 10);
    if (end == it->second.c_str() || *end != '\0' || v < 0)
        throw FormatError(path + ": " + key + " is '" + it->second + "', not a count");
    return v;
}

double qtm_rate(const QtmHeader& h, const ReadOptions& options, const std::string& path) {
    if (options.rate > 0.0) return options.rate;
    const auto it = h.keys.find("FREQUENCY");
    if (it == h.keys.end()) throw ReadOptionError(path + ": no FREQUENCY line", {ReadOption::kRate});
    char* end = nullptr;
    const double rate = std::strtod(it->second.c_str(), &end);
    if (end == it->second.c_str() || *end != '\0' || !(rate > 0.0) || !std::isfinite(rate))
        throw ReadOptionError(path + ": FREQUENCY is '" + it->second + "' (an external timebase?), not a frame rate",
                              {ReadOption::kRate});
    return rate;
}

// The first coordinate column: from the column-header row when there is
// one ("Frame<TAB>Time<TAB><name> X..."), else from the first data row.
std::size_t first_coordinate_column(detail::LineReader& reader, const std::vector<std::string>& names,
                                    std::size_t& columns) {
    std::string_view line;
    std::vector<std::string_view> cells;
    bool any = false;
    while ((any = reader.next(line)) && detail::trim(line).empty()) {}
    if (!any) throw FormatError(reader.path() + ": no data rows after the header");
    detail::split(line, '\t', cells);
    while (cells.size() > 1 && detail::trim(cells.back()).empty()) cells.pop_back();
    columns = cells.size();
    if (detail::trim(cells[0]) != "Frame") {
        reader.unread();
        return coordinate_offset(columns, names.size(), reader);
    }
    std::size_t first = 1;
    while (first < cells.size() && detail::trim(cells[first]) != names[0] + " X") ++first;
    if (first + 3 * names.size() > cells.size())
        reader.fail("the column header does not hold '" + names[0] + " X' and then X, Y, Z of all " +
                    std::to_string(names.size()) + " MARKER_NAMES");
    for (std::size_t m = 0; m < names.size(); ++m)
        for (std::size_t c = 0; c < 3; ++c) {
            const std::string want = names[m] + " " + "XYZ"[c];
            if (detail::trim(cells[first + 3 * m + c]) != want)
                reader.fail("column " + std::to_string(first + 3 * m + c + 1) + " is '" +
                            std::string(detail::utf8_prefix(detail::trim(cells[first + 3 * m + c]), 40)) +
                            "', expected '" + want + "' (MARKER_NAMES order)");
        }
    return first;
}

}  // namespace

Take read_qtm_tsv(const std::string& path, const ReadOptions& options) {
    detail::LineReader reader(path);
    const QtmHeader h = read_header(reader);
    const std::vector<std::string>& names = h.marker_names;
    const long num_markers = header_count(h, "NO_OF_MARKERS", path);
    if (num_markers >= 0 && static_cast<std::size_t>(num_markers) != names.size())
        throw FormatError(path + ": NO_OF_MARKERS says " + std::to_string(num_markers) + " but MARKER_NAMES holds " +
                          std::to_string(names.size()) + " names");
    const long num_frames = header_count(h, "NO_OF_FRAMES", path);
    std::size_t columns = 0;
    const std::size_t off = first_coordinate_column(reader, names, columns);
    const bool numbered = off > 0 && off + 3 * names.size() <= columns;
    detail::TakeBuilder builder(names, path);
    std::vector<double> row(names.size() * 3);
    std::vector<std::string_view> cells;
    std::string_view line;
    FrameNumbers frame_numbers(1);  // QTM counts frames from 1
    std::size_t frames = 0;
    while (reader.next(line)) {
        if (detail::trim(line).empty()) continue;
        detail::split(line, '\t', cells);
        if (cells.size() == columns + 1 && detail::trim(cells.back()).empty()) cells.pop_back();
        if (cells.size() != columns)
            reader.fail("row has " + std::to_string(cells.size()) + " fields, expected " + std::to_string(columns));
        if (numbered) frame_numbers.add(cells[0], reader, "Frame");
        for (std::size_t m = 0; m < names.size(); ++m) {
            double* xyz = &row[m * 3];
            for (std::size_t c = 0; c < 3; ++c) {
                const std::size_t k = off + m * 3 + c;
                xyz[c] = detail::parse_cell(cells[k], reader, k, names[m]);
            }
            if (xyz[0] == 0.0 && xyz[1] == 0.0 && xyz[2] == 0.0) xyz[0] = xyz[1] = xyz[2] = std::nan("");
            check_whole_sample(xyz, reader, names[m]);
        }
        builder.add_frame(row.data());
        ++frames;
    }
    if (frames == 0) throw FormatError(path + ": no data rows after the header");
    check_frame_count(path, "NO_OF_FRAMES", num_frames, frames);
    const double rate = qtm_rate(h, options, path);
    Take take;
    try {
        take = builder.build(rate, options.units.empty() ? "mm" : normalize_units(options.units),
                             frame_numbers.first());
    } catch (const std::invalid_argument& e) {
        throw FormatError(path + ": units " + e.what());
    }
    add_reader_warnings(take, reader);
    return take;
}

}  // namespace io
}  // namespace facecap_pcl
