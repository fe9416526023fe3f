// SPDX-License-Identifier: MIT
// facecap_pcl: the project's CSV layout.
//
//   # units: mm            <- "# key: value" metadata (units, rate, first_frame)
//   # rate: 120
//   frame,time_s,A_x,A_y,A_z,B_x,B_y,B_z[,A_flags,B_flags]
//   0,0.0,1.5,2.5,3.5,,,
//
// A missing sample is an empty (or NaN) cell. Columns named "*N_x" etc. are
// unlabeled fragments. "<name>_flags" columns keep the SampleFlag bits.
#include <algorithm>
#include <cctype>
#include <cmath>
#include <map>

#include "detail/atomic_file.h"
#include "detail/take_builder.h"
#include "detail/text_table.h"
#include "facecap_pcl/io/io.h"
#include "io_private.h"

namespace facecap_pcl {
namespace io {
namespace {

std::string lower(std::string s) {
    for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    return s;
}

bool ends_with(std::string_view s, std::string_view suffix) {
    return s.size() >= suffix.size() && s.substr(s.size() - suffix.size()) == suffix;
}

// The rate implied by a time column. Frames are consecutive (checked), so the
// whole span gives the step with the least rounding; the result is snapped
// to 0.001 Hz so that times printed to 6 decimals at 60 Hz give exactly 60.
double rate_from_times(const std::vector<double>& t) {
    if (t.size() < 2 || !std::isfinite(t.front()) || !std::isfinite(t.back())) return 0.0;
    const double span = t.back() - t.front();
    if (!(span > 0.0)) return 0.0;
    return std::round(1e3 * static_cast<double>(t.size() - 1) / span) / 1e3;
}

}  // namespace

Take read_csv(const std::string& path, double rate_override,
              const std::string& units_override) {
    detail::LineReader reader(path);
    std::map<std::string, std::string> meta;
    std::string_view line;
    std::vector<std::string_view> cells;
    bool have_header = false;
    while (reader.next(line)) {
        if (detail::trim(line).empty()) continue;
        if (line[0] == '#') {
            std::string_view body = detail::trim(line.substr(1));
            const std::size_t colon = body.find(':');
            if (colon != std::string_view::npos)
                meta[lower(std::string(detail::trim(body.substr(0, colon))))] =
                        std::string(detail::trim(body.substr(colon + 1)));
            continue;
        }
        have_header = true;
        break;
    }
    if (!have_header) reader.fail("no header line (expected 'frame,time_s,<name>_x,...')");
    detail::split(line, ',', cells);
    const std::size_t ncol = cells.size();
    std::vector<std::string> header;
    for (auto c : cells) header.emplace_back(detail::trim(c));
    if (header.empty() || lower(header[0]) != "frame")
        reader.fail("header must start with 'frame', found '" + header[0] + "'");
    std::size_t col = 1;
    int time_col = -1;
    if (ncol > 1 && lower(header[1]) == "time_s") time_col = static_cast<int>(col++);
    std::vector<std::string> names;
    std::vector<std::size_t> xyz_col;
    std::vector<std::size_t> flag_col;
    std::vector<std::string> flag_names;
    while (col < ncol) {
        const std::string& h = header[col];
        if (ends_with(h, "_flags")) {
            flag_names.push_back(h.substr(0, h.size() - 6));
            flag_col.push_back(col++);
            continue;
        }
        if (!ends_with(h, "_x") || col + 2 >= ncol ||
            header[col + 1] != h.substr(0, h.size() - 2) + "_y" ||
            header[col + 2] != h.substr(0, h.size() - 2) + "_z")
            reader.fail("header column " + std::to_string(col + 1) + " ('" + h +
                        "'): expected three columns <name>_x,<name>_y,<name>_z");
        names.push_back(h.substr(0, h.size() - 2));
        xyz_col.push_back(col);
        col += 3;
    }
    if (names.empty()) reader.fail("header names no marker columns");
    std::vector<std::size_t> flag_of(names.size(), SIZE_MAX);
    for (std::size_t k = 0; k < flag_names.size(); ++k) {
        auto it = std::find(names.begin(), names.end(), flag_names[k]);
        if (it == names.end())
            reader.fail("flags column '" + flag_names[k] + "_flags' names no marker");
        flag_of[it - names.begin()] = flag_col[k];
    }
    const bool with_flags = !flag_col.empty();
    detail::TakeBuilder builder(names, path);
    std::vector<double> row(names.size() * 3), times;
    std::vector<std::uint8_t> frow(names.size(), 0);
    long first_frame = 0, prev_frame = 0;
    std::size_t frames = 0;
    while (reader.next(line)) {
        if (detail::trim(line).empty()) continue;
        if (line[0] == '#') continue;
        detail::split(line, ',', cells);
        if (cells.size() != ncol)
            reader.fail("row has " + std::to_string(cells.size()) +
                        " fields but the header has " + std::to_string(ncol));
        const long fr = detail::parse_integer(cells[0], reader, 0, header[0]);
        if (frames == 0) first_frame = fr;
        else if (fr != prev_frame + 1)
            reader.fail("frame " + std::to_string(fr) + " follows frame " +
                        std::to_string(prev_frame) + " (frames must be consecutive)");
        prev_frame = fr;
        if (time_col >= 0)
            times.push_back(detail::parse_cell(cells[time_col], reader, time_col, header[time_col]));
        for (std::size_t m = 0; m < names.size(); ++m) {
            for (int c = 0; c < 3; ++c)
                row[m * 3 + c] = detail::parse_cell(cells[xyz_col[m] + c], reader,
                                                    xyz_col[m] + c, header[xyz_col[m] + c]);
            check_whole_sample(&row[m * 3], reader, names[m]);
            if (with_flags) {
                frow[m] = 0;
                if (flag_of[m] != SIZE_MAX && !detail::trim(cells[flag_of[m]]).empty()) {
                    const long v = detail::parse_integer(cells[flag_of[m]], reader,
                                                         flag_of[m], header[flag_of[m]]);
                    if (v < 0 || v > 255)
                        reader.fail("flags value " + std::to_string(v) + " out of 0..255");
                    frow[m] = static_cast<std::uint8_t>(v);
                }
            }
        }
        builder.add_frame(row.data());
        if (with_flags) builder.add_flags(frow.data());
        ++frames;
    }
    if (frames == 0) throw FormatError(path + ": no data rows after the header");
    double rate = rate_override;
    if (!(rate > 0.0) && meta.count("rate")) {
        const std::string& r = meta["rate"];
        char* end = nullptr;
        rate = std::strtod(r.c_str(), &end);
        if (end == r.c_str() || !(rate > 0) || !std::isfinite(rate))
            throw FormatError(path + ": bad '# rate:' value '" + r + "'");
    } else if (!(rate > 0.0)) {
        rate = rate_from_times(times);
    }
    if (!(rate > 0.0))
        throw FormatError(path + ": no frame rate: the file has no '# rate:' line "
                          "and no usable time_s column; pass rate=...");
    if (meta.count("first_frame")) {
        try {
            first_frame = std::stol(meta["first_frame"]);
        } catch (const std::exception&) {
            throw FormatError(path + ": bad '# first_frame:' value '" + meta["first_frame"] + "'");
        }
    }
    if (!units_override.empty()) meta["units"] = units_override;
    if (!meta.count("units"))
        throw FormatError(path + ": no '# units:' line; pass units=\"mm\" (or cm, m)");
    try {
        return builder.build(rate, normalize_units(meta["units"]), first_frame);
    } catch (const std::invalid_argument& e) {
        throw FormatError(path + ": '# units:' " + e.what());
    }
}

void write_csv(const Take& take, const std::string& path) {
    const std::size_t m = take.num_markers(), u = take.num_unlabeled();
    std::vector<std::string> cols;
    for (const auto& n : take.names()) cols.push_back(n);
    for (auto& n : unlabeled_column_names(take)) cols.push_back(std::move(n));
    // Names are written unquoted, so refuse those that would not read back
    // as the same name (a TRC or C3D label may hold a comma).
    check_writable_names(cols, path, "CSV", ",\n\r");
    check_has_frames(take, path, "CSV");
    detail::AtomicFile file(path, take.source_path());
    std::ofstream& out = file.stream();
    bool with_flags = false;
    for (auto f : take.flags()) with_flags |= (f & ~kCaptured) != 0;
    out << "# facecap_pcl take\n# units: " << take.units() << "\n# rate: ";
    std::string s;
    detail::append_number(s, take.rate());
    out << s << "\n# first_frame: " << take.first_frame() << "\nframe,time_s";
    for (const auto& c : cols) out << ',' << c << "_x," << c << "_y," << c << "_z";
    if (with_flags)
        for (const auto& n : take.names()) out << ',' << n << "_flags";
    out << '\n';
    std::string line;
    for (std::size_t f = 0; f < take.num_frames(); ++f) {
        line.clear();
        line += std::to_string(take.first_frame() + static_cast<long>(f));
        line += ',';
        detail::append_number(line, static_cast<double>(f) / take.rate());
        for (std::size_t j = 0; j < m; ++j) {
            const bool ok = take.present(f, j);
            for (int c = 0; c < 3; ++c) {
                line += ',';
                if (ok) detail::append_number(line, take.at(f, j)[c]);
            }
        }
        for (std::size_t j = 0; j < u; ++j) {
            const bool ok = take.unlabeled_present(f, j);
            for (int c = 0; c < 3; ++c) {
                line += ',';
                if (ok) detail::append_number(line, take.unlabeled_at(f, j)[c]);
            }
        }
        if (with_flags)
            for (std::size_t j = 0; j < m; ++j) {
                line += ',';
                line += std::to_string(static_cast<int>(take.flag(f, j)));
            }
        line += '\n';
        out << line;
    }
    file.commit();
}

}  // namespace io
}  // namespace facecap_pcl
