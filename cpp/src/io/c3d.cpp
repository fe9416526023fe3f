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

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <set>
#include <utility>

#include "detail/atomic_file.h"
#include "detail/take_builder.h"
#include "detail/text_table.h"
#include "facecap_pcl/io/io.h"
#include "io_private.h"

namespace facecap_pcl {
namespace io {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::uint16_t word_le(const unsigned char* b) {
    return static_cast<std::uint16_t>(b[0] | (b[1] << 8));
}

// What the parameter walk keeps of one parameter: its group id, type
// (-1 char, 1 byte, 2 int, 4 float), number of values and first value.
struct C3dParam {
    int group = 0;
    int type = 0;
    std::uintmax_t count = 0;
    double first = 0.0;
};

// The parameter section as ezc3d will see it: groups by id, parameters by
// (group id, name); a later record of the same name replaces an earlier one.
struct C3dParams {
    std::map<int, std::string> groups;
    std::map<std::pair<int, std::string>, C3dParam> params;

    // ezc3d finds a group by exact name, the lowest id first.
    int group_id(const std::string& name) const {
        for (const auto& [id, n] : groups)
            if (n == name) return id;
        return 0;
    }
    const C3dParam* find(const std::string& group, const std::string& name) const {
        const int id = group_id(group);
        if (id == 0) return nullptr;
        auto it = params.find({id, name});
        return it == params.end() ? nullptr : &it->second;
    }
    // Values of NAME, NAME2, NAME3 ... together (ezc3d's SCALE/OFFSET lists).
    std::uintmax_t chained_count(const std::string& group, const std::string& name) const {
        std::uintmax_t n = 0;
        for (int i = 1;; ++i) {
            const C3dParam* p = find(group, i == 1 ? name : name + std::to_string(i));
            if (!p) return n;
            n += p->count;
        }
    }
};

// A processor-format float (84 Intel: IEEE little-endian; 85 DEC: words
// swapped, exponent 2 higher), decoded as ezc3d does.
double c3d_float(const unsigned char* b, unsigned proc) {
    unsigned char ieee[4] = {b[0], b[1], b[2], b[3]};
    if (proc == 85) {
        ieee[0] = b[2];
        ieee[1] = b[3];
        ieee[2] = b[0];
        ieee[3] = b[1] != 0 ? static_cast<unsigned char>(b[1] - 1) : b[1];
    }
    float f;
    std::memcpy(&f, ieee, 4);
    return f;
}

// Walks the parameter records the way ezc3d will read them and refuses what
// ezc3d would trust blindly: a record running past the end of the file, a
// negative name/description length (ezc3d turns it into a 4 GB allocation),
// a character parameter without dimensions (ezc3d indexes an empty vector),
// dimensions whose data are not in the file, or a next-record offset that
// does not point where the record ends. `start` is the parameter section's
// first byte; records begin 4 bytes later.
C3dParams walk_c3d_parameters(std::ifstream& in, const std::string& path, std::uintmax_t size,
                              std::uintmax_t start, unsigned proc) {
    C3dParams out;
    std::uintmax_t pos = start + 4;
    int record = 1;
    auto fail = [&](const std::string& what) {
        throw FormatError(path + ": malformed C3D parameter section: record " +
                          std::to_string(record) + " (at byte " + std::to_string(pos) +
                          "): " + what);
    };
    unsigned char b[256];
    auto read_at = [&](std::uintmax_t at, std::size_t n) {
        if (at + n > size) fail("runs past the end of the file");
        in.clear();
        in.seekg(static_cast<std::streamoff>(at));
        if (!in.read(reinterpret_cast<char*>(b), static_cast<std::streamsize>(n)))
            fail("cannot be read");
    };
    auto s8 = [&](std::uintmax_t at) {
        read_at(at, 1);
        return static_cast<int>(static_cast<signed char>(b[0]));
    };
    for (;; ++record) {
        const int name_len = s8(pos);
        if (name_len == 0) return out;  // the end of the section
        const int id = s8(pos + 1);
        if (id == 0) fail("group id 0");
        const std::size_t n = static_cast<std::size_t>(std::abs(name_len));
        read_at(pos + 2, n);
        const std::string name(reinterpret_cast<const char*>(b), n);
        const std::uintmax_t offset_at = pos + 2 + n;
        read_at(offset_at, 2);
        const std::uintmax_t offset = word_le(b);
        std::uintmax_t p = offset_at + 2;
        if (id < 0) {  // a group
            out.groups[-id] = name;
        } else {
            C3dParam prm;
            prm.group = id;
            prm.type = s8(p++);
            if (prm.type != -1 && prm.type != 1 && prm.type != 2 && prm.type != 4)
                fail("parameter '" + name + "' has unknown type " + std::to_string(prm.type));
            const int dims = s8(p++);
            if (dims < 0 || dims > 7)
                fail("parameter '" + name + "' has " + std::to_string(dims) +
                     " dimensions (0 to 7 allowed)");
            if (dims == 0 && prm.type == -1)
                fail("character parameter '" + name + "' has no dimensions");
            prm.count = 1;
            for (int d = 0; d < dims; ++d) {
                read_at(p++, 1);
                prm.count *= b[0];
                if (prm.count > size)
                    fail("parameter '" + name + "' needs more bytes than the file has");
            }
            const std::uintmax_t width = static_cast<std::uintmax_t>(std::abs(prm.type));
            if (prm.count > 0 && prm.type != -1) {
                read_at(p, width);
                if (prm.type == 1) prm.first = static_cast<signed char>(b[0]);
                else if (prm.type == 2) prm.first = static_cast<std::int16_t>(word_le(b));
                else prm.first = c3d_float(b, proc);
            }
            p += prm.count * width;
            out.params[{id, name}] = prm;
        }
        const int desc_len = s8(p++);
        if (desc_len < 0) fail("negative description length " + std::to_string(desc_len));
        p += static_cast<std::uintmax_t>(desc_len);
        if (p > size) fail("runs past the end of the file");
        if (offset == 0) return out;  // the last record
        if (offset_at + offset != p)
            fail("ends at byte " + std::to_string(p) + " but its next-record offset points to byte " +
                 std::to_string(offset_at + offset));
        pos = p;
    }
}

// Checks a C3D file before ezc3d reads it, so that a truncated or hostile
// file is refused with a clear message instead of being read past its end or
// driving ezc3d into huge allocations, out-of-range indexing or undefined
// float-to-integer casts. ezc3d takes the frame, point and analog counts
// from the parameters where they disagree with the header, so the checks use
// the counts it will use. Only Intel/DEC files are checked; ezc3d rejects
// MIPS files itself.
void check_c3d_file(const std::string& path) {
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
    if (proc != 84 && proc != 85) return;  // MIPS or garbage: ezc3d refuses it
    const C3dParams prm = walk_c3d_parameters(
            in, path, size, static_cast<std::uintmax_t>(param_block - 1) * 512, proc);
    auto bad = [&](const std::string& what) { throw FormatError(path + ": " + what); };

    // Parameters ezc3d reads as value [0]: present means at least one value.
    for (const char* key : {"POINT:USED", "POINT:FRAMES", "POINT:RATE", "POINT:SCALE",
                            "ANALOG:USED", "ANALOG:RATE", "ANALOG:GEN_SCALE",
                            "ROTATION:DATA_START", "ROTATION:USED", "ROTATION:RATIO",
                            "ROTATION:RATE"}) {
        const std::string k(key);
        const std::size_t colon = k.find(':');
        const C3dParam* q = prm.find(k.substr(0, colon), k.substr(colon + 1));
        if (q && q->count == 0) bad("C3D parameter " + k + " has no value");
        if (q && q->type == -1) bad("C3D parameter " + k + " is text, not a number");
        if (q && !std::isfinite(q->first)) bad("C3D parameter " + k + " is not a finite number");
    }
    auto value = [&](const char* group, const char* name, double fallback) {
        const C3dParam* q = prm.find(group, name);
        return q ? q->first : fallback;
    };
    // Rates: ezc3d casts rate * 10000 to int and rate ratios to size_t.
    const double header_rate = c3d_float(h + 20, proc);
    const double point_rate = value("POINT", "RATE", 0.0);
    const double analog_rate = value("ANALOG", "RATE", 0.0);
    constexpr double kMaxRate = 200000.0;
    if (!(header_rate >= 0.0 && header_rate <= kMaxRate))
        bad("C3D header frame rate " + std::to_string(header_rate) + " is not in 0.." +
            std::to_string(static_cast<int>(kMaxRate)) + " Hz");
    if (!(point_rate >= 0.0 && point_rate <= kMaxRate))
        bad("C3D POINT:RATE " + std::to_string(point_rate) + " is not in 0..200000 Hz");
    if (!(analog_rate >= 0.0 && analog_rate <= 1e6 * kMaxRate))
        bad("C3D ANALOG:RATE " + std::to_string(analog_rate) + " is out of range");

    // The counts ezc3d will use (ezc3d::c3d::updateHeader).
    const double used = value("POINT", "USED", 0.0);
    const double analog_used = value("ANALOG", "USED", 0.0);
    if (used < 0) bad("C3D POINT:USED is negative");
    if (analog_used < 0) bad("C3D ANALOG:USED is negative");
    const auto points = static_cast<std::uintmax_t>(used);
    const auto analogs = static_cast<std::uintmax_t>(analog_used);
    if (points == 0) bad("C3D file has no 3D points (POINT:USED is 0)");
    std::uintmax_t sub = word_le(h + 18);  // analog samples per frame
    if (point_rate >= 1.0) {
        const double ratio = analog_rate / point_rate;
        if (ratio > 65535.0) bad("C3D ANALOG:RATE / POINT:RATE is over 65535");
        const bool shadow = prm.group_id("SHADOW") != 0;
        if (!(sub == 1 && shadow)) sub = static_cast<std::uintmax_t>(ratio);
    }
    std::uintmax_t first = word_le(h + 6), last = word_le(h + 8);
    if (first != 0) {
        --first;
        if (last != 0) --last;
    }
    const bool rotations = prm.group_id("ROTATION") != 0;
    const C3dParam* fr = prm.find("POINT", "FRAMES");
    std::uintmax_t frames_param = 0;
    if (fr) {
        if (fr->type == 4 && !(fr->first >= 0.0 && fr->first < 2147483647.0))
            bad("C3D POINT:FRAMES " + std::to_string(fr->first) + " is out of range");
        const long v = static_cast<long>(fr->first);
        frames_param = v < 0 || fr->count > 1 ? static_cast<std::uint16_t>(v)
                                              : static_cast<std::uintmax_t>(v);
    }
    // Unset header frames (last before first) make ezc3d read to the end of
    // the file, as does 65535 frames without rotations; both are bounded by
    // the file size, but the rotation reader then indexes frames never read.
    bool counted = last >= first;
    std::uintmax_t frames = counted ? last - first + 1 : 0;
    if (frames_param != 0) {
        frames = frames_param;
        counted = true;
    }
    if (counted && frames == 0xFFFF && !rotations) counted = false;
    if (!counted && rotations)
        bad("C3D header and POINT:FRAMES give no frame count, which rotation data need");

    const std::uintmax_t data_block = word_le(h + 16);
    if (data_block == 0) bad("C3D header has no data start block");
    const std::uintmax_t data_at = (data_block - 1) * 512;
    // The fewest bytes a frame takes: integer points (8 bytes), or float (16)
    // when the one POINT:SCALE says so; 2-byte analog samples.
    const double scale = value("POINT", "SCALE", -1.0);
    const std::uintmax_t per_point =
            prm.chained_count("POINT", "SCALE") <= 1 && scale < 0 ? 16 : 8;
    const std::uintmax_t per_frame = points * per_point + analogs * sub * 2;
    if (analogs > 0 && sub > 0) {
        // ezc3d indexes the scale and offset lists by channel.
        const bool shadow = prm.group_id("SHADOW") != 0;
        const std::uintmax_t scales = prm.chained_count("ANALOG", "SCALE");
        const std::uintmax_t offsets = prm.chained_count("ANALOG", "OFFSET");
        if (!(shadow && scales == 0) && scales < analogs)
            bad("C3D ANALOG:SCALE has " + std::to_string(scales) + " values for " +
                std::to_string(analogs) + " analog channels");
        if (!(shadow && offsets == 0) && offsets < analogs)
            bad("C3D ANALOG:OFFSET has " + std::to_string(offsets) + " values for " +
                std::to_string(analogs) + " analog channels");
    }
    const std::uintmax_t shown = counted ? frames : 1;
    if (data_at > size || (size - data_at) / per_frame < shown)
        bad("truncated C3D: " + std::to_string(shown) + " frames of " + std::to_string(points) +
            " points and " + std::to_string(analogs) + "x" + std::to_string(sub) +
            " analog samples need at least " + std::to_string(data_at + shown * per_frame) +
            " bytes but the file has " + std::to_string(size) + " bytes");
    if (rotations) {
        const std::uintmax_t rot_block = static_cast<std::uintmax_t>(
                std::max(0.0, value("ROTATION", "DATA_START", 0.0)));
        const double rot_used = value("ROTATION", "USED", 0.0);
        double ratio = value("ROTATION", "RATIO", -1.0);
        if (!prm.find("ROTATION", "RATIO")) {
            // ezc3d divides by the header rate after taking POINT:RATE into it.
            const double frame_rate =
                    point_rate != 0.0 && static_cast<int>(point_rate * 10000) !=
                                                 static_cast<int>(header_rate * 10000)
                            ? point_rate
                            : header_rate;
            const double rate = value("ROTATION", "RATE", 0.0);
            ratio = frame_rate > 0.0 ? rate / frame_rate : -1.0;
        }
        if (!(rot_used >= 0.0 && rot_used <= 65535.0 && ratio >= 0.0 && ratio <= 65535.0))
            bad("C3D ROTATION:USED or its rate ratio is out of range");
        const std::uintmax_t per_rot_frame = static_cast<std::uintmax_t>(rot_used) *
                                             static_cast<std::uintmax_t>(ratio) * 64;
        const std::uintmax_t rot_at = rot_block > 0 ? (rot_block - 1) * 512 : 0;
        if (per_rot_frame > 0 && (rot_at > size || (size - rot_at) / per_rot_frame < frames))
            bad("truncated C3D: the rotation data of " + std::to_string(frames) +
                " frames lie past the end of the file");
    }
}

// Labels that are model outputs (angles, forces ...), not markers.
std::set<std::string> non_marker_labels(const ezc3d::c3d& c3d) {
    std::set<std::string> out;
    const auto& point = c3d.parameters().group("POINT");
    for (const char* key : {"ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS", "REACTIONS"}) {
        if (!point.isParameter(key)) continue;
        const auto& prm = point.parameter(key);
        if (prm.type() != ezc3d::DATA_TYPE::CHAR) continue;
        for (const std::string& v : prm.valuesAsString()) {
            const std::string s(detail::trim(v));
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
    check_c3d_file(path);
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
        // Trimmed at both ends, as the text readers trim their names.
        const std::string s(detail::trim(labels[i]));
        if (skip.count(s)) continue;
        keep.push_back(i);
        names.push_back(s);
    }
    if (names.empty())
        throw FormatError(path + ": C3D file has no point labels (POINT:LABELS is empty or "
                          "names only model outputs such as angles)");
    const std::size_t frames = c3d->data().nbFrames();
    // As the text readers refuse a file without data rows (a take without
    // frames cannot be written as CSV or TRC and read back).
    if (frames == 0) throw FormatError(path + ": C3D file has no frames of point data");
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
    const std::size_t m = take.num_markers();
    std::vector<std::string> names = take.names();
    for (auto& n : unlabeled_column_names(take)) names.push_back(std::move(n));
    // The reader trims labels and ezc3d ends them at a NUL.
    check_writable_names(names, path, "C3D", std::string_view("\0", 1));
    check_has_frames(take, path, "C3D");
    detail::AtomicFile file(path, take.source_path());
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
