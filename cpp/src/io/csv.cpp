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
//
// A file without the header line (its first line is numbers, as tools that
// strip labels and frame numbers write) is x,y,z per marker on each row, or
// frame,time and then those; ReadOptions::names (else M1..Mn), rate and
// units say what the file does not.
#include <algorithm>
#include <cctype>
#include <charconv>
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

bool ends_with(std::string_view s, std::string_view suffix) {
    return s.size() >= suffix.size() && s.substr(s.size() - suffix.size()) == suffix;
}

using Meta = std::map<std::string, std::string>;

// The '# rate:' value, else the rate the time column implies; 0 when neither.
double rate_from_meta_or_times(const Meta& meta, const std::vector<double>& times, const std::string& path) {
    const auto it = meta.find("rate");
    if (it == meta.end()) return rate_from_times(times);
    const std::string& r = it->second;
    char* end = nullptr;
    const double rate = std::strtod(r.c_str(), &end);
    if (end == r.c_str() || !(rate > 0) || !std::isfinite(rate))
        throw FormatError(path + ": bad '# rate:' value '" + r + "'");
    return rate;
}

// True when the first cell is a number: the line is data, not a header.
bool starts_with_number(std::string_view line) {
    std::string_view cell = detail::trim(line.substr(0, line.find(',')));
    if (!cell.empty() && cell.front() == '+') cell.remove_prefix(1);
    double v = 0.0;
    const auto [ptr, ec] = std::from_chars(cell.data(), cell.data() + cell.size(), v);
    return !cell.empty() && ec == std::errc() && ptr == cell.data() + cell.size();
}

// How a headerless file's rows are laid out.
struct HeaderlessLayout {
    bool frame_and_time = false;  // the first two columns
    std::vector<std::string> names;
    bool generated_names = false;
};

// From the first row's field count: 3 per marker, or 2 more for frame and
// time; `names`, when given, must fit one of the two.
HeaderlessLayout headerless_layout(std::size_t fields, const std::vector<std::string>& names,
                                   const detail::LineReader& reader) {
    HeaderlessLayout layout;
    if (!names.empty()) {
        for (std::size_t m = 0; m < names.size(); ++m)
            if (names[m].empty() || names[m] != detail::trim(names[m]))
                throw std::invalid_argument("names: name " + std::to_string(m + 1) + " ('" + names[m] +
                                            "') is empty or has spaces at its ends");
        layout.frame_and_time = coordinate_offset(fields, names.size(), reader) == 2;
        layout.names = names;
        return layout;
    }
    if (fields % 3 == 1 || fields < 3)
        reader.fail("the first row has " + std::to_string(fields) +
                    " numbers: neither x,y,z per marker (a multiple of 3) nor frame and time "
                    "followed by x,y,z per marker");
    layout.frame_and_time = fields % 3 == 2;
    const std::size_t n = (fields - (layout.frame_and_time ? 2 : 0)) / 3;
    for (std::size_t m = 0; m < n; ++m) layout.names.push_back("M" + std::to_string(m + 1));
    layout.generated_names = true;
    return layout;
}

// The error for a headerless file that lacks the rate or the units: what it
// saw, what a header looks like, and which options supply the rest.
[[noreturn]] void fail_headerless(const detail::LineReader& reader, std::string_view first,
                                  const HeaderlessLayout& layout, std::vector<ReadOption> missing) {
    const std::string seen(detail::utf8_prefix(first, 60));
    const std::size_t n = layout.names.size();
    std::string problem = reader.path() + ":" + std::to_string(reader.line_number()) + ": no header: the first line '" +
                          seen + (seen.size() < first.size() ? "..." : "") + "' is data (" +
                          (layout.frame_and_time ? "frame, time and " : "") + std::to_string(n) +
                          " markers x (x, y, z)" + (layout.generated_names ? ", named M1..M" + std::to_string(n) : "") +
                          "); a header looks like '# rate: 120', '# units: mm', then "
                          "'frame,time_s,<name>_x,<name>_y,<name>_z,...'; without one the file needs "
                          "its frame rate and units given";
    throw ReadOptionError(
            std::move(problem), std::move(missing), ReadOptionError::Advice::kPass,
            layout.generated_names ? std::vector<ReadOption>{ReadOption::kNames} : std::vector<ReadOption>{});
}

Take read_headerless_csv(detail::LineReader& reader, std::string_view first, Meta meta, double rate_override,
                         const std::string& units_override, const std::vector<std::string>& names) {
    const std::string& path = reader.path();
    std::vector<std::string_view> cells;
    detail::split(first, ',', cells);
    const HeaderlessLayout layout = headerless_layout(cells.size(), names, reader);
    if (!units_override.empty()) meta["units"] = units_override;
    std::vector<ReadOption> missing;
    if (!(rate_override > 0.0) && !meta.count("rate") && !layout.frame_and_time) missing.push_back(ReadOption::kRate);
    if (!meta.count("units")) missing.push_back(ReadOption::kUnits);
    if (!missing.empty()) fail_headerless(reader, first, layout, std::move(missing));
    reader.unread();
    const std::size_t ncol = cells.size(), off = layout.frame_and_time ? 2 : 0;
    const std::size_t n = layout.names.size();
    detail::TakeBuilder builder(layout.names, path);
    std::vector<double> row(n * 3), times;
    FrameNumbers frame_numbers;
    std::size_t frames = 0;
    std::string_view line;
    while (reader.next(line)) {
        if (detail::trim(line).empty() || line[0] == '#') continue;
        detail::split(line, ',', cells);
        if (cells.size() != ncol)
            reader.fail("row has " + std::to_string(cells.size()) + " fields but the first row has " +
                        std::to_string(ncol));
        if (layout.frame_and_time) {
            frame_numbers.add(cells[0], reader, "frame");
            times.push_back(detail::parse_cell(cells[1], reader, 1, "time"));
        }
        for (std::size_t m = 0; m < n; ++m) {
            for (int c = 0; c < 3; ++c)
                row[m * 3 + c] = detail::parse_cell(cells[off + m * 3 + c], reader, off + m * 3 + c, layout.names[m]);
            check_whole_sample(&row[m * 3], reader, layout.names[m]);
        }
        builder.add_frame(row.data());
        ++frames;
    }
    const double rate = rate_override > 0.0 ? rate_override : rate_from_meta_or_times(meta, times, path);
    if (!(rate > 0.0))
        throw ReadOptionError(path + ": no frame rate: the file has no header and its time column "
                                     "gives none",
                              {ReadOption::kRate});
    Take take;
    try {
        take = builder.build(rate, normalize_units(meta["units"]), frame_numbers.first());
    } catch (const std::invalid_argument& e) {
        throw FormatError(path + ": units " + e.what());
    }
    if (layout.generated_names)
        take.add_warning("the file has no header: its " + std::to_string(n) + " markers are named M1..M" +
                         std::to_string(n) + " in column order");
    add_reader_warnings(take, reader);
    return take;
}

// The "# key: value" lines before the header into `meta` (keys in lower
// case); true with the first other non-blank line in `line`, false when the
// file has none.
bool read_csv_meta(detail::LineReader& reader, Meta& meta, std::string_view& line) {
    while (reader.next(line)) {
        if (detail::trim(line).empty()) continue;
        if (line[0] == '#') {
            std::string_view body = detail::trim(line.substr(1));
            const std::size_t colon = body.find(':');
            if (colon != std::string_view::npos)
                meta[ascii_lower(std::string(detail::trim(body.substr(0, colon))))] =
                        std::string(detail::trim(body.substr(colon + 1)));
            continue;
        }
        return true;
    }
    return false;
}

// What the header line says of the columns.
struct CsvColumns {
    std::vector<std::string> header;   // its cells, trimmed
    int time_col = -1;                 // the time_s column (-1: none)
    std::vector<std::string> names;    // the markers
    std::vector<std::size_t> xyz_col;  // each marker's <name>_x column
    std::vector<std::size_t> flag_of;  // each marker's <name>_flags column (SIZE_MAX: none)
    bool with_flags = false;           // any flags column
};

// frame[,time_s], then <name>_x,<name>_y,<name>_z per marker, with
// <name>_flags columns anywhere after them.
CsvColumns csv_columns(std::string_view line, const detail::LineReader& reader) {
    std::vector<std::string_view> cells;
    detail::split(line, ',', cells);
    const std::size_t ncol = cells.size();
    CsvColumns out;
    std::vector<std::string>& header = out.header;
    for (auto c : cells) header.emplace_back(detail::trim(c));
    if (header.empty() || ascii_lower(header[0]) != "frame")
        reader.fail("header must start with 'frame', found '" + header[0] + "'");
    std::size_t col = 1;
    if (ncol > 1 && ascii_lower(header[1]) == "time_s") out.time_col = static_cast<int>(col++);
    std::vector<std::string>& names = out.names;
    std::vector<std::size_t> flag_col;
    std::vector<std::string> flag_names;
    while (col < ncol) {
        const std::string& h = header[col];
        if (ends_with(h, "_flags")) {
            flag_names.push_back(h.substr(0, h.size() - 6));
            flag_col.push_back(col++);
            continue;
        }
        if (!ends_with(h, "_x") || col + 2 >= ncol || header[col + 1] != h.substr(0, h.size() - 2) + "_y" ||
            header[col + 2] != h.substr(0, h.size() - 2) + "_z")
            reader.fail("header column " + std::to_string(col + 1) + " ('" + h +
                        "'): expected three columns <name>_x,<name>_y,<name>_z");
        names.push_back(h.substr(0, h.size() - 2));
        out.xyz_col.push_back(col);
        col += 3;
    }
    if (names.empty()) reader.fail("header names no marker columns");
    out.flag_of.assign(names.size(), SIZE_MAX);
    for (std::size_t k = 0; k < flag_names.size(); ++k) {
        auto it = std::find(names.begin(), names.end(), flag_names[k]);
        if (it == names.end()) reader.fail("flags column '" + flag_names[k] + "_flags' names no marker");
        out.flag_of[it - names.begin()] = flag_col[k];
    }
    out.with_flags = !flag_col.empty();
    return out;
}

// One row's markers: x, y, z into `row`, and their flags (0 for an empty
// cell) into `frow` when the file has flags columns.
void parse_csv_markers(const std::vector<std::string_view>& cells, const detail::LineReader& reader,
                       const CsvColumns& cols, std::vector<double>& row, std::vector<std::uint8_t>& frow) {
    const std::vector<std::string>& header = cols.header;
    const std::vector<std::size_t>& xyz_col = cols.xyz_col;
    const std::vector<std::size_t>& flag_of = cols.flag_of;
    for (std::size_t m = 0; m < cols.names.size(); ++m) {
        for (int c = 0; c < 3; ++c)
            row[m * 3 + c] = detail::parse_cell(cells[xyz_col[m] + c], reader, xyz_col[m] + c, header[xyz_col[m] + c]);
        check_whole_sample(&row[m * 3], reader, cols.names[m]);
        if (cols.with_flags) {
            frow[m] = 0;
            if (flag_of[m] != SIZE_MAX && !detail::trim(cells[flag_of[m]]).empty()) {
                const long v = detail::parse_integer(cells[flag_of[m]], reader, flag_of[m], header[flag_of[m]]);
                if (v < 0 || v > 255) reader.fail("flags value " + std::to_string(v) + " out of 0..255");
                frow[m] = static_cast<std::uint8_t>(v);
            }
        }
    }
}

// The data rows into `builder`, their times into `times` (with a time_s
// column) and the first row's frame number into `first_frame`; frames must
// be consecutive. Returns the number of rows.
std::size_t read_csv_rows(detail::LineReader& reader, const CsvColumns& cols, detail::TakeBuilder& builder,
                          std::vector<double>& times, long& first_frame) {
    const std::vector<std::string>& header = cols.header;
    const std::size_t ncol = header.size();
    const int time_col = cols.time_col;
    std::vector<std::string_view> cells;
    std::vector<double> row(cols.names.size() * 3);
    std::vector<std::uint8_t> frow(cols.names.size(), 0);
    long prev_frame = 0;
    std::size_t frames = 0;
    std::string_view line;
    while (reader.next(line)) {
        if (detail::trim(line).empty()) continue;
        if (line[0] == '#') continue;
        detail::split(line, ',', cells);
        if (cells.size() != ncol)
            reader.fail("row has " + std::to_string(cells.size()) + " fields but the header has " +
                        std::to_string(ncol));
        const long fr = detail::parse_integer(cells[0], reader, 0, header[0]);
        if (frames == 0)
            first_frame = fr;
        else if (fr != prev_frame + 1)
            reader.fail("frame " + std::to_string(fr) + " follows frame " + std::to_string(prev_frame) +
                        " (frames must be consecutive)");
        prev_frame = fr;
        if (time_col >= 0) times.push_back(detail::parse_cell(cells[time_col], reader, time_col, header[time_col]));
        parse_csv_markers(cells, reader, cols, row, frow);
        builder.add_frame(row.data());
        if (cols.with_flags) builder.add_flags(frow.data());
        ++frames;
    }
    return frames;
}

// The take of the rows read: the rate given, else '# rate:', else the time
// column's; '# first_frame:' over the first row's frame number; the units
// given, else '# units:'.
Take csv_take(const std::string& path, const detail::LineReader& reader, detail::TakeBuilder& builder, Meta& meta,
              const std::vector<double>& times, long first_frame, double rate_override,
              const std::string& units_override) {
    const double rate = rate_override > 0.0 ? rate_override : rate_from_meta_or_times(meta, times, path);
    if (!(rate > 0.0))
        throw ReadOptionError(path + ": no frame rate: the file has no '# rate:' line and no usable "
                                     "time_s column",
                              {ReadOption::kRate});
    if (meta.count("first_frame")) {
        try {
            first_frame = std::stol(meta["first_frame"]);
        } catch (const std::exception&) {
            throw FormatError(path + ": bad '# first_frame:' value '" + meta["first_frame"] + "'");
        }
    }
    if (!units_override.empty()) meta["units"] = units_override;
    if (!meta.count("units")) throw ReadOptionError(path + ": no '# units:' line", {ReadOption::kUnits});
    Take take;
    try {
        take = builder.build(rate, normalize_units(meta["units"]), first_frame);
    } catch (const std::invalid_argument& e) {
        throw FormatError(path + ": '# units:' " + e.what());
    }
    add_reader_warnings(take, reader);
    return take;
}

}  // namespace

Take read_csv(const std::string& path, double rate_override, const std::string& units_override,
              const std::vector<std::string>& column_names) {
    detail::LineReader reader(path);
    Meta meta;
    std::string_view line;
    if (!read_csv_meta(reader, meta, line)) reader.fail("no header line (expected 'frame,time_s,<name>_x,...')");
    if (starts_with_number(line))
        return read_headerless_csv(reader, line, std::move(meta), rate_override, units_override, column_names);
    if (!column_names.empty())
        throw ReadOptionError(path + ": the header names the markers; names are for the columns "
                                     "of a headerless CSV",
                              {ReadOption::kNames}, ReadOptionError::Advice::kDrop);
    const CsvColumns cols = csv_columns(line, reader);
    detail::TakeBuilder builder(cols.names, path);
    std::vector<double> times;
    long first_frame = 0;
    const std::size_t frames = read_csv_rows(reader, cols, builder, times, first_frame);
    if (frames == 0) throw FormatError(path + ": no data rows after the header");
    return csv_take(path, reader, builder, meta, times, first_frame, rate_override, units_override);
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
