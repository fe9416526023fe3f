// SPDX-License-Identifier: MIT
// facecap_pcl: Vicon Nexus "Trajectories" CSV exports (read only).
//
//   Trajectories
//   100                                   <- frame rate
//   ,,Subject:A,,,Subject:B,,,            <- a label every third column
//   Frame,Sub Frame,X,Y,Z,X,Y,Z
//   ,,mm,mm,mm,mm,mm,mm                   <- units
//   1,0,1.0,2.0,3.0,,,                    <- data; an empty field is missing
//   (a blank line ends the section)
#include <cmath>
#include <cstdlib>

#include "detail/take_builder.h"
#include "detail/text_table.h"
#include "facecap_pcl/io/io.h"
#include "io_private.h"

namespace facecap_pcl {
namespace io {

Take read_vicon_csv(const std::string& path) {
    detail::LineReader reader(path);
    std::string_view line;
    std::vector<std::string_view> cells;
    auto need = [&](const char* what) {
        if (!reader.next(line)) throw FormatError(path + ": file ends before the " + std::string(what) + " row");
    };
    need("'Trajectories'");
    detail::split(line, ',', cells);
    if (detail::trim(cells[0]) != "Trajectories")
        reader.fail("not a Vicon Trajectories CSV (first row is not 'Trajectories')");
    need("frame rate");
    detail::split(line, ',', cells);
    const double rate = detail::parse_cell(cells[0], reader, 0, "rate");
    if (!(rate > 0.0)) reader.fail("frame rate must be a positive number");
    need("labels");
    detail::split(line, ',', cells);
    std::vector<std::string> full;
    for (std::size_t c = 2; c < cells.size(); c += 3) {
        std::string_view label = detail::trim(cells[c]);
        for (std::size_t k = 1; k < 3 && c + k < cells.size(); ++k)
            if (!detail::trim(cells[c + k]).empty())
                reader.fail("column " + std::to_string(c + k + 1) + ": labels must stand every third column");
        full.emplace_back(label);
    }
    while (!full.empty() && full.back().empty()) full.pop_back();
    const std::vector<std::string> names = without_subject_prefixes(full);
    if (names.empty()) reader.fail("no trajectory labels");
    need("'Frame,Sub Frame,X,Y,Z' header");
    detail::split(line, ',', cells);
    if (detail::trim(cells[0]) != "Frame") reader.fail("expected the 'Frame,Sub Frame,X,Y,Z,...' header row");
    const std::size_t ncol = 2 + names.size() * 3;
    if (cells.size() < ncol)
        reader.fail("header row has " + std::to_string(cells.size()) + " fields, the labels need " +
                    std::to_string(ncol));
    need("units");
    detail::split(line, ',', cells);
    std::string units = cells.size() > 2 ? std::string(detail::trim(cells[2])) : "mm";
    detail::TakeBuilder builder(names, path);
    std::vector<double> row(names.size() * 3);
    long first_frame = 0, prev = 0;
    std::size_t frames = 0;
    while (reader.next(line)) {
        if (detail::trim(line).empty()) break;  // end of the Trajectories section
        detail::split(line, ',', cells);
        if (cells.size() < ncol || cells.size() > ncol + 1)
            reader.fail("row has " + std::to_string(cells.size()) + " fields, expected " + std::to_string(ncol));
        const long fr = detail::parse_integer(cells[0], reader, 0, "Frame");
        if (frames == 0)
            first_frame = fr;
        else if (fr != prev + 1)
            reader.fail("frame " + std::to_string(fr) + " follows frame " + std::to_string(prev) +
                        " (frames must be consecutive)");
        prev = fr;
        for (std::size_t m = 0; m < names.size(); ++m) {
            for (int c = 0; c < 3; ++c)
                row[m * 3 + c] = detail::parse_cell(cells[2 + m * 3 + c], reader, 2 + m * 3 + c, names[m]);
            check_whole_sample(&row[m * 3], reader, names[m]);
        }
        builder.add_frame(row.data());
        ++frames;
    }
    if (frames == 0) throw FormatError(path + ": no data rows");
    try {
        normalize_units(units);
    } catch (const std::invalid_argument& e) {
        reader.fail(std::string("units row: ") + e.what());
    }
    // Vicon numbers frames from 1; the take keeps the file's numbering.
    Take take = builder.build(rate, units, first_frame);
    add_reader_warnings(take, reader);
    return take;
}

}  // namespace io
}  // namespace facecap_pcl
