// SPDX-License-Identifier: MIT
// facecap_pcl: TRC (Motion Analysis / OpenSim) marker files.
//
//   PathFileType<TAB>4<TAB>(X/Y/Z)<TAB>name.trc
//   DataRate CameraRate NumFrames NumMarkers Units OrigDataRate OrigDataStartFrame OrigNumFrames
//   120 120 810 41 mm 120 1 810
//   Frame#<TAB>Time<TAB>M1<TAB><TAB><TAB>M2 ...
//   <TAB><TAB>X1<TAB>Y1<TAB>Z1<TAB>X2 ...
//   (optional blank line)
//   1<TAB>0.000<TAB>x<TAB>y<TAB>z ...       <- empty fields are missing samples
#include <cmath>
#include <filesystem>
#include <limits>

#include "detail/atomic_file.h"
#include "detail/take_builder.h"
#include "detail/text_table.h"
#include "facecap_pcl/io/io.h"
#include "io_private.h"

namespace facecap_pcl {
namespace io {

Take read_trc(const std::string& path) {
    detail::LineReader reader(path);
    std::string_view line;
    std::vector<std::string_view> cells;
    auto need = [&](const char* what) {
        if (!reader.next(line)) throw FormatError(path + ": file ends before the " + std::string(what) + " line");
    };
    need("PathFileType");
    if (line.substr(0, 12) != "PathFileType")
        reader.fail("not a TRC file (first line does not start with 'PathFileType')");
    need("DataRate keys");
    detail::split(line, '\t', cells);
    const std::vector<std::string> keys(cells.begin(), cells.end());  // outlives the line
    need("DataRate values");
    detail::split(line, '\t', cells);
    if (cells.size() < keys.size()) reader.fail("the header values line has fewer fields than its keys line");
    double rate = 0.0;
    long num_frames = -1, num_markers = -1;
    std::string units = "mm";
    for (std::size_t k = 0; k < keys.size(); ++k) {
        const std::string_view key = detail::trim(keys[k]);
        if (key == "DataRate")
            rate = detail::parse_cell(cells[k], reader, k, key);
        else if (key == "NumFrames" || key == "NumMarkers") {
            const long v = detail::parse_integer(cells[k], reader, k, key);
            if (v < 0) reader.fail(std::string(key) + " is " + std::to_string(v) + " (must not be negative)");
            (key == "NumFrames" ? num_frames : num_markers) = v;
        } else if (key == "Units")
            units = std::string(detail::trim(cells[k]));
    }
    if (!(rate > 0.0)) reader.fail("DataRate must be a positive number");
    need("marker names");
    detail::split(line, '\t', cells);
    if (cells.size() < 2 || detail::trim(cells[0]) != "Frame#")
        reader.fail("expected the 'Frame#<TAB>Time<TAB><markers>' line");
    std::vector<std::string> names;
    for (std::size_t c = 2; c < cells.size(); ++c) {
        const std::string_view n = detail::trim(cells[c]);
        if (!n.empty()) {
            if ((c - 2) % 3 != 0)
                reader.fail("marker name '" + std::string(n) + "' in column " + std::to_string(c + 1) +
                            " is not on an X column");
            names.emplace_back(n);
        }
    }
    if (names.empty()) reader.fail("no marker names");
    if (num_markers >= 0 && static_cast<std::size_t>(num_markers) != names.size())
        reader.fail("NumMarkers says " + std::to_string(num_markers) + " but " + std::to_string(names.size()) +
                    " marker names follow");
    need("X1/Y1/Z1");
    const std::size_t ncol = 2 + names.size() * 3;
    detail::TakeBuilder builder(names, path);
    std::vector<double> row(names.size() * 3);
    long first_frame = 0, prev = 0;
    std::size_t frames = 0;
    // Short rows are padded with missing samples, so a small file of bare
    // "frame<TAB>time" rows under a header naming many markers would make a
    // take thousands of times its size. A file that writes its empty fields
    // holds at least one byte per coordinate (8 in the take); allow 16 bytes
    // of take per byte of file, plus 16 MB for small files.
    std::error_code size_ec;
    const std::uintmax_t file_bytes = std::filesystem::file_size(path, size_ec);
    const std::uintmax_t max_take_bytes =
            size_ec ? std::numeric_limits<std::uintmax_t>::max() : 16 * file_bytes + (16u << 20);
    const std::uintmax_t frame_bytes = names.size() * 3 * sizeof(double);
    while (reader.next(line)) {
        if (detail::trim(line).empty()) continue;
        if ((frames + 1) * frame_bytes > max_take_bytes)
            reader.fail("the rows give far fewer fields than the " + std::to_string(names.size()) +
                        " markers need: " + std::to_string(frames + 1) + " frames would take " +
                        std::to_string(((frames + 1) * frame_bytes) >> 20) + " MB for a file of " +
                        std::to_string(file_bytes) +
                        " bytes (short rows are padded with missing "
                        "samples)");
        detail::split(line, '\t', cells);
        // Some writers drop trailing empty fields of missing markers.
        if (cells.size() > ncol + 1 || cells.size() < 2)
            reader.fail("row has " + std::to_string(cells.size()) + " fields, expected " + std::to_string(ncol));
        const long fr = detail::parse_integer(cells[0], reader, 0, "Frame#");
        if (frames == 0)
            first_frame = fr;
        else if (fr != prev + 1)
            reader.fail("frame " + std::to_string(fr) + " follows frame " + std::to_string(prev) +
                        " (frames must be consecutive)");
        prev = fr;
        detail::parse_cell(cells[1], reader, 1, "Time");
        for (std::size_t m = 0; m < names.size(); ++m) {
            for (int c = 0; c < 3; ++c) {
                const std::size_t k = 2 + m * 3 + c;
                row[m * 3 + c] = k < cells.size() ? detail::parse_cell(cells[k], reader, k, names[m]) : std::nan("");
            }
            check_whole_sample(&row[m * 3], reader, names[m]);
        }
        builder.add_frame(row.data());
        ++frames;
    }
    if (frames == 0) throw FormatError(path + ": no data rows");
    check_frame_count(path, "NumFrames", num_frames, frames);
    try {
        normalize_units(units);
    } catch (const std::invalid_argument& e) {
        throw FormatError(path + ": Units: " + e.what());
    }
    Take take = builder.build(rate, units, first_frame - 1);  // TRC counts from 1
    add_reader_warnings(take, reader);
    return take;
}

void write_trc(const Take& take, const std::string& path) {
    const std::size_t m = take.num_markers(), u = take.num_unlabeled();
    const std::size_t n = m + u;
    const std::vector<std::string> fragments = unlabeled_column_names(take);
    check_writable_names(take.names(), path, "TRC", "\t\n\r");
    check_writable_names(fragments, path, "TRC", "\t\n\r");
    check_has_frames(take, path, "TRC");
    detail::AtomicFile file(path, take.source_path());
    std::ofstream& out = file.stream();
    std::string rate;
    detail::append_number(rate, take.rate());
    const std::string base = std::filesystem::path(path).filename().string();
    out << "PathFileType\t4\t(X/Y/Z)\t" << base << "\n"
        << "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\t"
           "OrigDataStartFrame\tOrigNumFrames\n"
        << rate << '\t' << rate << '\t' << take.num_frames() << '\t' << n << '\t' << take.units() << '\t' << rate
        << '\t' << take.first_frame() + 1 << '\t' << take.num_frames() << "\nFrame#\tTime";
    for (std::size_t j = 0; j < n; ++j) out << '\t' << (j < m ? take.names()[j] : fragments[j - m]) << "\t\t";
    out << "\n\t";
    for (std::size_t j = 0; j < n; ++j) out << "\tX" << j + 1 << "\tY" << j + 1 << "\tZ" << j + 1;
    out << "\n\n";
    std::string line;
    for (std::size_t f = 0; f < take.num_frames(); ++f) {
        line = std::to_string(take.first_frame() + static_cast<long>(f) + 1);
        line += '\t';
        detail::append_number(line, static_cast<double>(f) / take.rate());
        for (std::size_t j = 0; j < n; ++j) {
            const bool ok = j < m ? take.present(f, j) : take.unlabeled_present(f, j - m);
            for (int c = 0; c < 3; ++c) {
                line += '\t';
                if (ok) detail::append_number(line, j < m ? take.at(f, j)[c] : take.unlabeled_at(f, j - m)[c]);
            }
        }
        line += '\n';
        out << line;
    }
    file.commit();
}

}  // namespace io
}  // namespace facecap_pcl
