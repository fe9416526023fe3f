// SPDX-License-Identifier: MIT
// facecap_pcl: OptiTrack Motive CSV exports (read only), as "Data Export: CSV"
// of the Motive documentation (docs.optitrack.com/motive/data-export/
// data-export-csv) describes them:
//
//   Format Version,1.23,Take Name,t,Capture Frame Rate,120.000000,Export Frame Rate,120.000000,
//       ...,Rotation Type,Quaternion,Length Units,Meters,Coordinate Space,Global
//   (blank)
//   ,Type,Rigid Body,...,Marker,Marker,Marker        <- one cell per column
//   ,Name,Head,...,Face:Chin,Face:Chin,Face:Chin
//   ,ID,1,...,2,2,2
//   ,Parent,...                                      <- format 1.24 on (Motive 3)
//   ,,Rotation,...,Position,Position,Position
//   Frame,Time (Seconds),X,...,X,Y,Z
//   0,0.000000,...,12.3,45.6,78.9                    <- an empty field is missing
//
// The rows of the header are told apart by their label (the first non-empty
// of the first two cells), so an optional row or a TimeCode column changes
// nothing. Columns of type "Marker" with kind "Position" and axes X, Y, Z are
// markers, "Unlabeled ..." and "Active ..." ones unlabeled fragments; other
// Marker columns (quality, size) are dropped, and the columns of other types
// (rigid bodies and bones: poses; their "... Marker" constraint columns:
// where the solver expects a marker, not where one was seen) are skipped with
// a take warning.
#include <algorithm>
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

// The header's rows, one cell per column (empty where a row is short).
struct MotiveHeader {
    std::map<std::string, std::string> info;  // "Format Version" -> "1.23", ...
    std::vector<std::string> type, name, kind, axis;
    std::size_t columns = 0;
};

// A point (marker or fragment) and its X column.
struct PointColumns {
    std::string name;
    std::size_t x_column = 0;
};

std::vector<std::string> row_cells(std::string_view line) {
    std::vector<std::string_view> cells;
    detail::split(line, ',', cells);
    std::vector<std::string> out;
    for (auto c : cells) out.emplace_back(detail::trim(c));
    return out;
}

// Line 1: "key,value" pairs.
std::map<std::string, std::string> read_info_line(std::string_view line, const detail::LineReader& reader) {
    const std::vector<std::string> cells = row_cells(line);
    if (cells.empty() || cells[0] != "Format Version")
        reader.fail("not a Motive CSV export (the first line does not start with 'Format Version')");
    std::map<std::string, std::string> info;
    for (std::size_t k = 0; k + 1 < cells.size(); k += 2) info[cells[k]] = cells[k + 1];
    return info;
}

// The rows from the blank line to the "Frame,Time (Seconds),..." row.
MotiveHeader read_header(detail::LineReader& reader) {
    MotiveHeader h;
    std::string_view line;
    if (!reader.next(line)) throw FormatError(reader.path() + ": the file is empty");
    h.info = read_info_line(line, reader);
    std::vector<std::string> id;
    while (true) {
        if (!reader.next(line))
            throw FormatError(reader.path() + ": the file ends before the 'Frame,Time (Seconds),...' row");
        std::vector<std::string> cells = row_cells(line);
        const bool blank = std::all_of(cells.begin(), cells.end(), [](const std::string& c) { return c.empty(); });
        if (blank) continue;
        if (cells[0] == "Frame") {
            h.axis = std::move(cells);
            break;
        }
        const std::string label = !cells[0].empty() ? cells[0] : cells.size() > 1 ? cells[1] : "";
        if (label == "Type")
            h.type = std::move(cells);
        else if (label == "Name")
            h.name = std::move(cells);
        else if (label == "ID")
            id = std::move(cells);
        else if (label.empty())
            h.kind = std::move(cells);
        else if (label != "Parent")
            reader.fail("unexpected header row '" + std::string(detail::utf8_prefix(label, 40)) +
                        "' (expected Type, Name, ID, Parent, the Position / Rotation row or 'Frame,...')");
    }
    if (h.type.empty() || h.name.empty() || h.kind.empty())
        reader.fail("the header lacks its " +
                    std::string(h.type.empty()   ? "Type"
                                : h.name.empty() ? "Name"
                                                 : "Position / Rotation") +
                    " row");
    if (h.axis.size() < 2 || (h.axis[1] != "Time (Seconds)" && h.axis[1] != "Time"))
        reader.fail("expected 'Frame,Time (Seconds),...'");
    h.columns = h.axis.size();
    // A row may end early (trailing empty cells) or by one empty cell late.
    if (h.type.size() > h.columns + 1)
        reader.fail("the Type row has " + std::to_string(h.type.size()) + " columns, the Frame row " +
                    std::to_string(h.columns));
    for (auto* row : {&h.type, &h.name, &h.kind}) row->resize(h.columns);
    return h;
}

bool is_unlabeled_motive_name(const std::string& name) {
    return name.rfind("Unlabeled", 0) == 0 || name.rfind("Active", 0) == 0;
}

// The marker columns; `skipped` collects "Rigid Body 'Head'" and the like.
std::vector<PointColumns> marker_columns(const MotiveHeader& h, const detail::LineReader& reader,
                                         std::vector<std::string>& skipped) {
    std::vector<PointColumns> points;
    for (std::size_t c = 2; c < h.columns;) {
        const std::string& type = h.type[c];
        if (type.empty()) {  // TimeCode and the like
            ++c;
            continue;
        }
        if (type != "Marker") {
            const std::string what = type + " '" + h.name[c] + "'";
            if (skipped.empty() || skipped.back() != what) skipped.push_back(what);
            ++c;
            continue;
        }
        if (h.kind[c] != "Position") {  // Marker Quality, Marker Size
            ++c;
            continue;
        }
        const bool xyz = c + 2 < h.columns && h.axis[c] == "X" && h.axis[c + 1] == "Y" && h.axis[c + 2] == "Z" &&
                         h.type[c + 1] == type && h.type[c + 2] == type && h.name[c + 1] == h.name[c] &&
                         h.name[c + 2] == h.name[c] && h.kind[c + 1] == "Position" && h.kind[c + 2] == "Position";
        if (!xyz)
            reader.fail("column " + std::to_string(c + 1) + ": marker '" + h.name[c] +
                        "' needs Position X, Y, Z in three columns");
        if (h.name[c].empty()) reader.fail("column " + std::to_string(c + 1) + ": a marker without a name");
        points.push_back({is_unlabeled_motive_name(h.name[c]) ? "*" + h.name[c] : h.name[c], c});
        c += 3;
    }
    return points;
}

double motive_rate(const MotiveHeader& h, const ReadOptions& options, const std::vector<double>& times,
                   const std::string& path) {
    if (options.rate > 0.0) return options.rate;
    for (const char* key : {"Export Frame Rate", "Capture Frame Rate"}) {
        const auto it = h.info.find(key);
        if (it == h.info.end()) continue;
        char* end = nullptr;
        const double rate = std::strtod(it->second.c_str(), &end);
        if (end != it->second.c_str() && *end == '\0' && rate > 0.0 && std::isfinite(rate)) return rate;
        throw ReadOptionError(path + ": line 1: '" + key + "' is '" + it->second + "', not a frame rate",
                              {ReadOption::kRate});
    }
    const double rate = rate_from_times(times);
    if (rate > 0.0) return rate;
    throw ReadOptionError(path + ": no frame rate: line 1 has no 'Export Frame Rate' and the time "
                                 "column gives none",
                          {ReadOption::kRate});
}

std::string motive_units(const MotiveHeader& h, const ReadOptions& options, const std::string& path) {
    if (!options.units.empty()) return options.units;
    const auto it = h.info.find("Length Units");
    if (it == h.info.end()) throw ReadOptionError(path + ": line 1 has no 'Length Units'", {ReadOption::kUnits});
    const std::string u = ascii_lower(it->second);
    if (u == "meters" || u == "m") return "m";
    if (u == "centimeters" || u == "cm") return "cm";
    if (u == "millimeters" || u == "mm") return "mm";
    throw ReadOptionError(
            path + ": line 1: 'Length Units' is '" + it->second + "' (expected Meters, Centimeters or Millimeters)",
            {ReadOption::kUnits});
}

std::string skipped_warning(const std::vector<std::string>& skipped) {
    std::string list;
    for (std::size_t i = 0; i < skipped.size() && i < 5; ++i) list += (i ? ", " : "") + skipped[i];
    if (skipped.size() > 5) list += " and " + std::to_string(skipped.size() - 5) + " more";
    return "skipped the columns of " + list +
           ": rigid-body and bone poses and their marker constraints are not marker positions";
}

}  // namespace

Take read_optitrack_csv(const std::string& path, const ReadOptions& options) {
    detail::LineReader reader(path);
    const MotiveHeader h = read_header(reader);
    std::vector<std::string> skipped;
    const std::vector<PointColumns> points = marker_columns(h, reader, skipped);
    if (points.empty())
        reader.fail("no marker columns (Type 'Marker', Position X, Y, Z)" +
                    std::string(skipped.empty() ? "" : "; the file holds only " + skipped.front() + "..."));
    std::vector<std::string> full;
    for (const auto& p : points) full.push_back(p.name);
    const std::vector<std::string> names = without_subject_prefixes(full);
    detail::TakeBuilder builder(names, path);
    const std::size_t needed = points.back().x_column + 3;
    std::vector<double> row(points.size() * 3), times;
    std::vector<std::string_view> cells;
    std::string_view line;
    FrameNumbers frame_numbers;
    std::size_t frames = 0;
    while (reader.next(line)) {
        if (detail::trim(line).empty()) continue;
        detail::split(line, ',', cells);
        if (cells.size() < needed || cells.size() > h.columns + 1)
            reader.fail("row has " + std::to_string(cells.size()) + " fields, expected " + std::to_string(h.columns));
        frame_numbers.add(cells[0], reader, "Frame");
        times.push_back(detail::parse_cell(cells[1], reader, 1, "Time (Seconds)"));
        for (std::size_t m = 0; m < points.size(); ++m) {
            for (std::size_t c = 0; c < 3; ++c) {
                const std::size_t k = points[m].x_column + c;
                row[m * 3 + c] = detail::parse_cell(cells[k], reader, k, names[m]);
            }
            check_whole_sample(&row[m * 3], reader, names[m]);
        }
        builder.add_frame(row.data());
        ++frames;
    }
    if (frames == 0) throw FormatError(path + ": no data rows after the 'Frame,Time (Seconds),...' row");
    const double rate = motive_rate(h, options, times, path);
    const std::string units = motive_units(h, options, path);
    Take take;
    try {
        take = builder.build(rate, normalize_units(units), frame_numbers.first());
    } catch (const std::invalid_argument& e) {
        throw FormatError(path + ": units " + e.what());
    }
    if (!skipped.empty()) take.add_warning(skipped_warning(skipped));
    add_reader_warnings(take, reader);
    return take;
}

}  // namespace io
}  // namespace facecap_pcl
