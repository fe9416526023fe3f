// SPDX-License-Identifier: MIT
// facecap_pcl: C3D through ezc3d's C++ library.
//
// A sample is missing when its residual is negative (the C3D rule, which
// ezc3d applies) or when it is exactly (0,0,0): many files store gaps that way
// with a non-negative residual, and ezc3d alone reports no gap there.
#include <ezc3d/Data.h>
#include <ezc3d/Frame.h>
#include <ezc3d/Header.h>
#include <ezc3d/Parameters.h>
#include <ezc3d/Points.h>
#include <ezc3d/ezc3d.h>

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <limits>
#include <set>

#include "detail/atomic_file.h"
#include "detail/take_builder.h"
#include "detail/text_table.h"
#include "facecap_pcl/io/io.h"

namespace facecap_pcl {
namespace io {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::uint16_t word_le(const unsigned char* b) {
    return static_cast<std::uint16_t>(b[0] | (b[1] << 8));
}

// Checks the 512-byte header against the file size before ezc3d reads it, so
// that a truncated or hostile file is refused with a clear message instead of
// being read past its end. Only Intel/DEC (little-endian words) are checked;
// ezc3d rejects MIPS files itself.
void check_c3d_size(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw IoError("cannot open '" + path + "' for reading");
    std::error_code ec;
    const std::uintmax_t size = std::filesystem::file_size(path, ec);
    if (ec) throw IoError("cannot stat '" + path + "': " + ec.message());
    unsigned char h[512];
    if (size < 512 || !in.read(reinterpret_cast<char*>(h), 512))
        throw FormatError(path + ": not a C3D file (shorter than its 512-byte header)");
    if (h[1] != 0x50)
        throw FormatError(path + ": not a C3D file (header byte 2 is not 0x50)");
    const unsigned param_block = h[0];
    if (param_block == 0 || static_cast<std::uintmax_t>(param_block) * 512 > size)
        throw FormatError(path + ": truncated C3D (the parameter section at block " +
                          std::to_string(param_block) + " lies past the end of the file)");
    unsigned char p[4];
    in.seekg((param_block - 1) * 512);
    if (!in.read(reinterpret_cast<char*>(p), 4))
        throw FormatError(path + ": truncated C3D (no parameter section)");
    const unsigned proc = p[3];
    if (proc != 84 && proc != 85) return;  // MIPS: left to ezc3d
    const std::size_t points = word_le(h + 2);
    const std::size_t analogs = word_le(h + 4);
    const std::size_t first = word_le(h + 6), last = word_le(h + 8);
    const std::size_t data_block = word_le(h + 16);
    // The scale factor's sign says float (negative) or integer data; its sign
    // bit is in byte 3 for Intel floats and in byte 1 for DEC floats.
    const bool is_float = proc == 84 ? (h[15] & 0x80) != 0 : (h[13] & 0x80) != 0;
    if (last < first) return;  // some writers leave the header frames unset
    const std::size_t frames = last - first + 1;
    const std::size_t per_frame = (points * 4 + analogs) * (is_float ? 4 : 2);
    if (data_block == 0) throw FormatError(path + ": C3D header has no data start block");
    const std::uintmax_t need =
            static_cast<std::uintmax_t>(data_block - 1) * 512 + frames * per_frame;
    if (need > size)
        throw FormatError(path + ": truncated C3D: the header declares " +
                          std::to_string(frames) + " frames of " + std::to_string(points) +
                          " points (" + std::to_string(need) + " bytes) but the file has " +
                          std::to_string(size) + " bytes");
}

// Labels that are model outputs (angles, forces ...), not markers.
std::set<std::string> non_marker_labels(const ezc3d::c3d& c3d) {
    std::set<std::string> out;
    const auto& point = c3d.parameters().group("POINT");
    for (const char* key : {"ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS", "REACTIONS"}) {
        if (!point.isParameter(key)) continue;
        const auto& prm = point.parameter(key);
        if (prm.type() != ezc3d::DATA_TYPE::CHAR) continue;
        for (std::string s : prm.valuesAsString()) {
            while (!s.empty() && s.back() == ' ') s.pop_back();
            if (!s.empty()) out.insert(s);
        }
    }
    return out;
}

std::string point_units(const ezc3d::c3d& c3d) {
    const auto& point = c3d.parameters().group("POINT");
    if (!point.isParameter("UNITS")) return "mm";
    const auto& prm = point.parameter("UNITS");
    if (prm.type() != ezc3d::DATA_TYPE::CHAR || prm.valuesAsString().empty()) return "mm";
    std::string u = prm.valuesAsString()[0];
    while (!u.empty() && u.back() == ' ') u.pop_back();
    return u.empty() ? "mm" : u;
}

// ezc3d's setFirstFrame moves only the header's first frame, so its last
// frame word would still say num_frames (1-based) and other readers would see
// too few frames. Patch word 5 of our own temporary file: first + frames, 1-based,
// capped at 0xFFFF as the C3D standard asks (POINT:FRAMES then holds the count).
void fix_last_frame(const std::string& path, long first_frame, std::size_t frames) {
    if (frames == 0) return;
    const std::size_t last = std::min<std::size_t>(
            static_cast<std::size_t>(first_frame) + frames, 0xFFFF);
    std::fstream f(path, std::ios::binary | std::ios::in | std::ios::out);
    if (!f) throw IoError("cannot reopen '" + path + "' to finish its header");
    const unsigned char w[2] = {static_cast<unsigned char>(last & 0xFF),
                                static_cast<unsigned char>(last >> 8)};
    f.seekp(8);
    f.write(reinterpret_cast<const char*>(w), 2);
    if (!f) throw IoError("cannot finish the header of '" + path + "'");
}

}  // namespace

Take read_c3d(const std::string& path) {
    check_c3d_size(path);
    std::unique_ptr<ezc3d::c3d> c3d;
    try {
        c3d = std::make_unique<ezc3d::c3d>(path);
    } catch (const std::exception& e) {
        throw FormatError(path + ": cannot read C3D: " + e.what());
    }
    std::vector<std::string> labels;
    std::string units;
    double rate = 0.0;
    try {
        labels = c3d->pointNames();
        units = point_units(*c3d);
        rate = c3d->header().frameRate();
    } catch (const std::exception& e) {
        throw FormatError(path + ": malformed C3D parameters: " + e.what());
    }
    const std::set<std::string> skip = non_marker_labels(*c3d);
    std::vector<std::size_t> keep;
    std::vector<std::string> names;
    for (std::size_t i = 0; i < labels.size(); ++i) {
        std::string s = labels[i];
        while (!s.empty() && s.back() == ' ') s.pop_back();
        if (skip.count(s)) continue;
        keep.push_back(i);
        names.push_back(s);
    }
    const std::size_t frames = c3d->data().nbFrames();
    const std::size_t npts = c3d->header().nb3dPoints();
    for (std::size_t i : keep)
        if (i >= npts)
            throw FormatError(path + ": label " + std::to_string(i + 1) + " ('" + labels[i] +
                              "') has no point data (" + std::to_string(npts) +
                              " points per frame)");
    detail::TakeBuilder builder(names, path);
    builder.reserve(frames);
    std::vector<double> row(names.size() * 3), res(names.size());
    for (std::size_t f = 0; f < frames; ++f) {
        const auto& pts = c3d->data().frame(f).points();
        if (pts.nbPoints() < npts)
            throw FormatError(path + ": frame " + std::to_string(f) + " has " +
                              std::to_string(pts.nbPoints()) + " points, expected " +
                              std::to_string(npts));
        for (std::size_t j = 0; j < keep.size(); ++j) {
            const auto& p = pts.point(keep[j]);
            const double x = p.x(), y = p.y(), z = p.z(), r = p.residual();
            const bool gap = !(r >= 0.0) || (x == 0.0 && y == 0.0 && z == 0.0) ||
                             !std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z);
            row[j * 3] = gap ? kNaN : x;
            row[j * 3 + 1] = gap ? kNaN : y;
            row[j * 3 + 2] = gap ? kNaN : z;
            res[j] = gap ? -1.0 : r;
        }
        builder.add_frame(row.data());
        builder.add_residuals(res.data());
    }
    if (!(rate > 0.0)) throw FormatError(path + ": C3D frame rate is not positive");
    try {
        normalize_units(units);
    } catch (const std::invalid_argument& e) {
        throw FormatError(path + ": POINT:UNITS: " + e.what());
    }
    return builder.build(rate, units, static_cast<long>(c3d->header().firstFrame()));
}

void write_c3d(const Take& take, const std::string& path) {
    detail::AtomicFile file(path, take.source_path());
    const std::size_t m = take.num_markers(), u = take.num_unlabeled();
    std::vector<std::string> names = take.names();
    for (std::size_t j = 0; j < u; ++j) {
        const std::string& n = take.unlabeled_names()[j];
        names.push_back(detail::is_unlabeled_name(n) ? n : "*" + (n.empty() ? std::to_string(j) : n));
    }
    if (take.first_frame() < 0)
        throw std::invalid_argument("cannot write '" + path + "': C3D frames start at 0 or later, first_frame is " +
                                    std::to_string(take.first_frame()));
    try {
        ezc3d::c3d c3d;
        ezc3d::ParametersNS::GroupNS::Parameter rate("RATE");
        rate.set(std::vector<double>{take.rate()}, {1});
        c3d.parameter("POINT", rate);
        c3d.point(names);
        std::vector<ezc3d::DataNS::Frame> frames;
        frames.reserve(take.num_frames());
        for (std::size_t f = 0; f < take.num_frames(); ++f) {
            ezc3d::DataNS::Points3dNS::Points pts(names.size());
            for (std::size_t j = 0; j < names.size(); ++j) {
                ezc3d::DataNS::Points3dNS::Point p;
                const bool ok = j < m ? take.present(f, j) : take.unlabeled_present(f, j - m);
                if (!ok) {
                    p.set(0.0, 0.0, 0.0, -1.0);  // written as residual -1: a gap
                } else {
                    const auto v = j < m ? take.at(f, j) : take.unlabeled_at(f, j - m);
                    double r = 0.0;
                    if (j < m && take.has_residuals()) r = std::max(0.0, take.residuals()[f * m + j]);
                    p.set(v.x(), v.y(), v.z(), r);
                }
                pts.point(p, j);
            }
            ezc3d::DataNS::Frame frame;
            frame.add(pts);
            frames.push_back(std::move(frame));
        }
        c3d.frames(frames);
        // POINT:UNITS only now: set before the points, ezc3d writes files
        // with 255 or more points that no reader (ezc3d included) accepts.
        ezc3d::ParametersNS::GroupNS::Parameter units("UNITS");
        units.set(std::vector<std::string>{take.units()}, {1});
        c3d.parameter("POINT", units);
        c3d.setFirstFrame(static_cast<std::size_t>(take.first_frame()));
        c3d.write(file.temp_path());
        fix_last_frame(file.temp_path(), take.first_frame(), take.num_frames());
    } catch (const std::invalid_argument&) {
        throw;
    } catch (const std::exception& e) {
        throw IoError("cannot write C3D '" + path + "': " + e.what());
    }
    file.commit();
}

}  // namespace io
}  // namespace facecap_pcl
