// SPDX-License-Identifier: MIT
// facecap_pcl: format detection and the read / write entry points.
#include <algorithm>
#include <cctype>
#include <filesystem>
#include <fstream>

#include "detail/text_encoding.h"
#include "detail/text_table.h"
#include "facecap_pcl/io/io.h"
#include "io_private.h"

namespace facecap_pcl {
namespace io {
namespace {

// The formats, parsed once from the option or the file; their names live in
// kFormats only.
enum class Format { kC3d, kTrc, kCsv, kViconCsv, kOptitrackCsv, kQtmTsv };

struct FormatName {
    Format format;
    const char* name;
};
constexpr FormatName kFormats[] = {{Format::kC3d, "c3d"},
                                   {Format::kTrc, "trc"},
                                   {Format::kCsv, "csv"},
                                   {Format::kViconCsv, "vicon_csv"},
                                   {Format::kOptitrackCsv, "optitrack_csv"},
                                   {Format::kQtmTsv, "qtm_tsv"}};

const char* format_name(Format f) {
    for (const auto& fn : kFormats)
        if (fn.format == f) return fn.name;
    return "?";
}

std::string lower_suffix(const std::string& path) {
    return ascii_lower(std::filesystem::path(path).extension().string());
}

Format parse_format(const std::string& text) {
    const std::string f = ascii_lower(text);
    for (const auto& fn : kFormats)
        if (f == fn.name) return fn.format;
    throw std::invalid_argument("unknown format '" + text +
                                "' (expected c3d, trc, csv, vicon_csv, optitrack_csv or qtm_tsv)");
}

// A .csv file: Vicon and Motive exports say who wrote them on their first
// line (read through the decoding layer, so a BOM or UTF-16 changes nothing).
Format detect_csv_flavour(const std::string& path) {
    detail::LineReader reader(path);
    std::string_view first;
    if (!reader.next(first)) return Format::kCsv;
    if (first.compare(0, 12, "Trajectories") == 0) return Format::kViconCsv;
    if (first.compare(0, 14, "Format Version") == 0) return Format::kOptitrackCsv;
    return Format::kCsv;
}

Format detect(const std::string& path) {
    const std::string ext = lower_suffix(path);
    if (ext == ".c3d") return Format::kC3d;
    if (ext == ".trc") return Format::kTrc;
    if (ext == ".tsv") return Format::kQtmTsv;
    if (ext == ".csv") return detect_csv_flavour(path);
    throw ReadOptionError(
            path + ": cannot tell the format from the suffix '" + ext + "' (expected .c3d, .trc, .csv or .tsv)",
            {ReadOption::kFormat});
}

// Names reach Python as str, which needs UTF-8; the text readers decode
// their files, but a C3D label holds whatever bytes its writer chose.
void make_names_utf8(Take& take) {
    bool renamed = false;
    for (std::size_t m = 0; m < take.num_markers(); ++m)
        if (!detail::is_valid_utf8(take.names()[m])) {
            take.rename_marker(m, detail::to_utf8_name(take.names()[m]));
            renamed = true;
        }
    const auto& un = take.unlabeled_names();
    if (std::any_of(un.begin(), un.end(), [](const std::string& n) { return !detail::is_valid_utf8(n); })) {
        Take copy = take.without_unlabeled();
        for (std::size_t u = 0; u < take.num_unlabeled(); ++u) {
            const Take::Span sp = take.unlabeled_span(u);
            copy.add_unlabeled(detail::to_utf8_name(un[u]), sp.first,
                               std::vector<double>(sp.xyz, sp.xyz + 3 * sp.length));
        }
        take = std::move(copy);
        renamed = true;
    }
    if (renamed) take.add_warning("names that were not UTF-8 were read as Windows-1252 (Latin-1)");
}

}  // namespace

const char* read_option_name(ReadOption option) {
    switch (option) {
        case ReadOption::kFormat: return "format";
        case ReadOption::kRate: return "rate";
        case ReadOption::kUnits: return "units";
        case ReadOption::kNames: return "names";
    }
    return "?";
}

namespace {

// "rate=<Hz>", as a C++ or Python caller writes the option.
std::string option_example(ReadOption option) {
    switch (option) {
        case ReadOption::kFormat: return "format=\"...\"";
        case ReadOption::kRate: return "rate=<Hz>";
        case ReadOption::kUnits: return "units=\"mm\" (or \"cm\", \"m\")";
        case ReadOption::kNames: return "names=[...]";
    }
    return "?";
}

std::string advice_text(const std::vector<ReadOption>& options, ReadOptionError::Advice advice,
                        const std::vector<ReadOption>& optional) {
    std::string out = advice == ReadOptionError::Advice::kPass ? "; pass " : "; leave out ";
    for (std::size_t i = 0; i < options.size(); ++i) out += (i ? ", " : "") + option_example(options[i]);
    for (std::size_t i = 0; i < optional.size(); ++i) out += (i ? ", " : " (optional: ") + option_example(optional[i]);
    if (!optional.empty()) out += ")";
    return out;
}

}  // namespace

ReadOptionError::ReadOptionError(std::string problem, std::vector<ReadOption> options, Advice advice,
                                 std::vector<ReadOption> optional)
    : FormatError(problem + advice_text(options, advice, optional)),
      problem_(std::move(problem)),
      options_(std::move(options)),
      optional_(std::move(optional)),
      advice_(advice) {}

std::string detect_format(const std::string& path) { return format_name(detect(path)); }

Take read(const std::string& path, const ReadOptions& options) {
    std::error_code ec;
    if (!std::filesystem::exists(path, ec)) throw IoError("no such file: '" + path + "'");
    if (std::filesystem::is_directory(path, ec)) throw IoError("'" + path + "' is a folder, not a take file");
    const Format format = options.format.empty() ? detect(path) : parse_format(options.format);
    if (!options.names.empty() && format != Format::kCsv)
        throw ReadOptionError(path + ": a " + format_name(format) +
                                      " file names its markers itself; names are for the "
                                      "columns of a headerless CSV",
                              {ReadOption::kNames}, ReadOptionError::Advice::kDrop);
    Take take;
    switch (format) {
        case Format::kC3d: take = read_c3d(path, options.computed_points); break;
        case Format::kTrc: take = read_trc(path); break;
        case Format::kViconCsv: take = read_vicon_csv(path); break;
        case Format::kOptitrackCsv: take = read_optitrack_csv(path, options); break;
        case Format::kQtmTsv: take = read_qtm_tsv(path, options); break;
        case Format::kCsv: take = read_csv(path, options.rate, options.units, options.names); break;
    }
    if (options.rate > 0.0) take.set_rate(options.rate);
    if (!options.units.empty()) take.set_units(options.units);
    make_names_utf8(take);
    return take;
}

void write(const Take& take, const std::string& path, const WriteOptions& options) {
    Format format = Format::kCsv;
    if (!options.format.empty()) {
        format = parse_format(options.format);
    } else {
        const std::string ext = lower_suffix(path);
        if (ext == ".c3d")
            format = Format::kC3d;
        else if (ext == ".trc")
            format = Format::kTrc;
        else if (ext == ".csv")
            format = Format::kCsv;
        else
            throw std::invalid_argument("cannot tell the output format from '" + path + "' (use .c3d, .trc or .csv)");
    }
    switch (format) {
        case Format::kC3d: write_c3d(take, path); break;
        case Format::kTrc: write_trc(take, path); break;
        case Format::kCsv: write_csv(take, path); break;
        case Format::kViconCsv:
        case Format::kOptitrackCsv:
        case Format::kQtmTsv:
            throw std::invalid_argument(std::string("writing ") + format_name(format) +
                                        " is not supported; write .csv, .trc or .c3d");
    }
}

}  // namespace io
}  // namespace facecap_pcl
