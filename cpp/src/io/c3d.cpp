// SPDX-License-Identifier: MIT
// facecap_pcl: C3D through ezc3d's C++ library.
//
// A sample is missing when its residual is negative (the C3D rule, which
// ezc3d applies) or when it is exactly (0,0,0): many files store gaps that way
// with a non-negative residual, and ezc3d alone reports no gap there.
//
// Long takes: ezc3d holds every sample as objects of its own (a Point in a
// Points in a Frame), several times the take's raw size in memory and tens
// of seconds for an hour of face markers. So ezc3d reads and writes the
// header and parameters only, and the 3-D point data section is decoded and
// encoded here in blocks of about 8 MB, with ezc3d's own arithmetic and
// frame counting (read_blocks, write_point_data): writing needs no memory
// beyond one block, and reading goes into the take itself (docs/performance.md
// has the figures). The takes and the files are the same as through ezc3d's
// objects, a path kept as the reference (c3d_private.h,
// tests/cpp/test_c3d_blocks.cpp) and for files with rotation data.
#include <ezc3d/Analogs.h>
#include <ezc3d/AnalogsInfo.h>
#include <ezc3d/AnalogsSubframe.h>
#include <ezc3d/Data.h>
#include <ezc3d/Frame.h>
#include <ezc3d/Header.h>
#include <ezc3d/Parameters.h>
#include <ezc3d/Points.h>
#include <ezc3d/PointsInfo.h>
#include <ezc3d/RotationsInfo.h>
#include <ezc3d/ezc3d.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <ios>
#include <limits>
#include <map>
#include <memory>
#include <set>
#include <sstream>
#include <stdexcept>
#include <utility>

#include "c3d_flags.h"
#include "c3d_private.h"
#include "detail/atomic_file.h"
#include "detail/take_builder.h"
#include "detail/text_encoding.h"
#include "detail/text_table.h"
#include "facecap_pcl/io/io.h"
#include "io_private.h"

namespace facecap_pcl {
namespace io {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::uint16_t word_le(const unsigned char* b) { return static_cast<std::uint16_t>(b[0] | (b[1] << 8)); }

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
C3dParams walk_c3d_parameters(std::ifstream& in, const std::string& path, std::uintmax_t size, std::uintmax_t start,
                              unsigned proc) {
    C3dParams out;
    std::uintmax_t pos = start + 4;
    int record = 1;
    auto fail = [&](const std::string& what) {
        throw FormatError(path + ": malformed C3D parameter section: record " + std::to_string(record) + " (at byte " +
                          std::to_string(pos) + "): " + what);
    };
    unsigned char b[256];
    auto read_at = [&](std::uintmax_t at, std::size_t n) {
        if (at + n > size) fail("runs past the end of the file");
        in.clear();
        in.seekg(static_cast<std::streamoff>(at));
        if (!in.read(reinterpret_cast<char*>(b), static_cast<std::streamsize>(n))) fail("cannot be read");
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
                fail("parameter '" + name + "' has " + std::to_string(dims) + " dimensions (0 to 7 allowed)");
            if (dims == 0 && prm.type == -1) fail("character parameter '" + name + "' has no dimensions");
            prm.count = 1;
            for (int d = 0; d < dims; ++d) {
                read_at(p++, 1);
                prm.count *= b[0];
                if (prm.count > size) fail("parameter '" + name + "' needs more bytes than the file has");
            }
            const std::uintmax_t width = static_cast<std::uintmax_t>(std::abs(prm.type));
            if (prm.count > 0 && prm.type != -1) {
                read_at(p, width);
                if (prm.type == 1)
                    prm.first = static_cast<signed char>(b[0]);
                else if (prm.type == 2)
                    prm.first = static_cast<std::int16_t>(word_le(b));
                else
                    prm.first = c3d_float(b, proc);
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

// What check_c3d_file found unusual but readable.
struct C3dFileCheck {
    std::vector<std::string> warnings;
    // Why the analog parameters do not fit the analog channels ("" when they
    // do). The points never need them (the blocks reader steps over the
    // analog samples), but ezc3d's objects index the lists by channel.
    std::string analog_misfit;
    // The analog samples per frame the writer used, when they are not the
    // count ezc3d derives (0 when they are): see writer_analog_samples.
    std::uintmax_t analog_samples_per_frame = 0;
};

// ezc3d steps over floor(ANALOG:RATE / POINT:RATE) analog samples per
// frame. When that ratio is not whole (EVaRT writes ANALOG:RATE 1000 with
// POINT:RATE 60, and 17 samples per frame), the writer's count is in the
// header: word 10, which word 3 confirms as channels x samples. Reading with
// ezc3d's count there shifts every frame by the missing samples, so that
// analog values are read as marker positions. Returns the header's count
// when the ratio is not whole and the two header words agree on a count
// other than ezc3d's, else 0.
std::uintmax_t writer_analog_samples(const unsigned char* h, double ratio, std::uintmax_t channels,
                                     std::uintmax_t ezc3d_count) {
    const std::uintmax_t per_frame = word_le(h + 18), measurements = word_le(h + 4);
    const bool whole = std::abs(ratio - std::round(ratio)) < 1e-6;
    if (whole || channels == 0 || per_frame == 0 || per_frame == ezc3d_count) return 0;
    return measurements == channels * per_frame ? per_frame : 0;
}

// One C3D file as check_c3d_file sees it: its header, its parameters as
// ezc3d will read them, and the rates and counts ezc3d will use, each step
// of the check adding what the next ones need.
struct C3dCheck {
    explicit C3dCheck(const std::string& p) : path(p) {}

    const std::string& path;
    std::uintmax_t size = 0;
    unsigned char h[512];
    unsigned proc = 0;
    C3dParams prm;
    double header_rate = 0.0, point_rate = 0.0, analog_rate = 0.0;
    std::uintmax_t points = 0, analogs = 0;
    std::uintmax_t sub = 0;  // analog samples per frame
    bool rotations = false;
    bool counted = false;  // false: ezc3d reads to the end of the file
    std::uintmax_t frames = 0;
    std::uintmax_t data_at = 0, per_frame = 0;  // the point data's first byte, a frame's fewest bytes
    C3dFileCheck out;

    [[noreturn]] void bad(const std::string& what) const { throw FormatError(path + ": " + what); }
    double value(const char* group, const char* name, double fallback) const {
        const C3dParam* q = prm.find(group, name);
        return q ? q->first : fallback;
    }
};

// The header, the processor type and the parameter section: what tells a
// C3D file from another, and one truncated before its parameters end.
void read_c3d_header_and_parameters(C3dCheck& c) {
    const std::string& path = c.path;
    std::ifstream in(path, std::ios::binary);
    if (!in) throw IoError("cannot open '" + path + "' for reading");
    std::error_code ec;
    const std::uintmax_t size = std::filesystem::file_size(path, ec);
    if (ec) throw IoError("cannot stat '" + path + "': " + ec.message());
    c.size = size;
    unsigned char* const h = c.h;
    if (size < 512 || !in.read(reinterpret_cast<char*>(h), 512))
        throw FormatError(path + ": not a C3D file (shorter than its 512-byte header)");
    if (h[1] != 0x50) throw FormatError(path + ": not a C3D file (header byte 2 is not 0x50)");
    const unsigned param_block = h[0];
    if (param_block == 0 || static_cast<std::uintmax_t>(param_block) * 512 > size)
        throw FormatError(path + ": truncated C3D (the parameter section at block " + std::to_string(param_block) +
                          " lies past the end of the file)");
    unsigned char p[4];
    in.seekg((param_block - 1) * 512);
    if (!in.read(reinterpret_cast<char*>(p), 4)) throw FormatError(path + ": truncated C3D (no parameter section)");
    const unsigned proc = p[3];
    if (proc == 86)
        throw FormatError(path +
                          ": C3D file in the MIPS (SGI, big-endian) processor format "
                          "(type 86), which is not supported (nor by ezc3d); save it "
                          "as Intel or DEC");
    if (proc != 84 && proc != 85)
        throw FormatError(path + ": not a C3D file (processor type " + std::to_string(proc) +
                          " in the parameter section; 84 Intel, 85 DEC or 86 MIPS expected)");
    c.proc = proc;
    c.prm = walk_c3d_parameters(in, path, size, static_cast<std::uintmax_t>(param_block - 1) * 512, proc);
}

// Parameters ezc3d reads as value [0]: present means at least one value.
// ANALOG:GEN_SCALE only scales the analog samples, which the points do not
// need.
void check_single_values(C3dCheck& c) {
    for (const char* key :
         {"POINT:USED", "POINT:FRAMES", "POINT:RATE", "POINT:SCALE", "ANALOG:USED", "ANALOG:RATE", "ANALOG:GEN_SCALE",
          "ROTATION:DATA_START", "ROTATION:USED", "ROTATION:RATIO", "ROTATION:RATE"}) {
        const std::string k(key);
        const std::size_t colon = k.find(':');
        const C3dParam* q = c.prm.find(k.substr(0, colon), k.substr(colon + 1));
        std::string what;
        if (q && q->count == 0)
            what = "C3D parameter " + k + " has no value";
        else if (q && q->type == -1)
            what = "C3D parameter " + k + " is text, not a number";
        else if (q && !std::isfinite(q->first))
            what = "C3D parameter " + k + " is not a finite number";
        if (what.empty()) continue;
        if (k != "ANALOG:GEN_SCALE") c.bad(what);
        if (c.out.analog_misfit.empty()) c.out.analog_misfit = what;
    }
}

// Rates: ezc3d casts rate * 10000 to int and rate ratios to size_t.
void check_c3d_rates(C3dCheck& c) {
    c.header_rate = c3d_float(c.h + 20, c.proc);
    c.point_rate = c.value("POINT", "RATE", 0.0);
    c.analog_rate = c.value("ANALOG", "RATE", 0.0);
    const double header_rate = c.header_rate, point_rate = c.point_rate, analog_rate = c.analog_rate;
    constexpr double kMaxRate = 200000.0;
    if (!(header_rate >= 0.0 && header_rate <= kMaxRate))
        c.bad("C3D header frame rate " + std::to_string(header_rate) + " is not in 0.." +
              std::to_string(static_cast<int>(kMaxRate)) + " Hz");
    if (!(point_rate >= 0.0 && point_rate <= kMaxRate))
        c.bad("C3D POINT:RATE " + std::to_string(point_rate) + " is not in 0..200000 Hz");
    if (!(analog_rate >= 0.0 && analog_rate <= 1e6 * kMaxRate))
        c.bad("C3D ANALOG:RATE " + std::to_string(analog_rate) + " is out of range");
}

// The point and analog channel counts and the analog samples per frame
// ezc3d will use (ezc3d::c3d::updateHeader), or the writer's count where
// ezc3d's would misread the frames.
void count_points_and_analogs(C3dCheck& c) {
    const double used = c.value("POINT", "USED", 0.0);
    const double analog_used = c.value("ANALOG", "USED", 0.0);
    if (used < 0) c.bad("C3D POINT:USED is negative");
    if (analog_used < 0) c.bad("C3D ANALOG:USED is negative");
    c.points = static_cast<std::uintmax_t>(used);
    c.analogs = static_cast<std::uintmax_t>(analog_used);
    if (c.points == 0) c.bad("C3D file has no 3D points (POINT:USED is 0)");
    std::uintmax_t sub = word_le(c.h + 18);  // analog samples per frame
    const double point_rate = c.point_rate, analog_rate = c.analog_rate;
    C3dFileCheck& out = c.out;
    if (point_rate >= 1.0) {
        const double ratio = analog_rate / point_rate;
        if (ratio > 65535.0) c.bad("C3D ANALOG:RATE / POINT:RATE is over 65535");
        const bool shadow = c.prm.group_id("SHADOW") != 0;
        if (!(sub == 1 && shadow)) sub = static_cast<std::uintmax_t>(ratio);
        out.analog_samples_per_frame = writer_analog_samples(c.h, ratio, c.analogs, sub);
        if (out.analog_samples_per_frame != 0) {
            std::ostringstream w;
            w << "ANALOG:RATE " << analog_rate << " Hz is not a whole multiple of POINT:RATE " << point_rate
              << " Hz; the frames are read with the header's " << out.analog_samples_per_frame
              << " analog samples per frame, not " << sub;
            out.warnings.push_back(w.str());
            sub = out.analog_samples_per_frame;
        }
    }
    c.sub = sub;
}

// The frame count ezc3d will use: POINT:FRAMES where it is set, else the
// header's first and last frames.
void count_c3d_frames(C3dCheck& c) {
    std::uintmax_t first = word_le(c.h + 6), last = word_le(c.h + 8);
    if (first != 0) {
        --first;
        if (last != 0) --last;
    }
    c.rotations = c.prm.group_id("ROTATION") != 0;
    const C3dParam* fr = c.prm.find("POINT", "FRAMES");
    std::uintmax_t frames_param = 0;
    if (fr) {
        if (fr->type == 4 && !(fr->first >= 0.0 && fr->first < 2147483647.0))
            c.bad("C3D POINT:FRAMES " + std::to_string(fr->first) + " is out of range");
        const long v = static_cast<long>(fr->first);
        frames_param = v < 0 || fr->count > 1 ? static_cast<std::uint16_t>(v) : static_cast<std::uintmax_t>(v);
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
    if (counted && frames == 0xFFFF && !c.rotations) counted = false;
    if (!counted && c.rotations) c.bad("C3D header and POINT:FRAMES give no frame count, which rotation data need");
    c.counted = counted;
    c.frames = frames;
}

// Where the point data start, and the fewest bytes a frame takes: integer
// points (8 bytes), or float (16) when the one POINT:SCALE says so; 2-byte
// analog samples.
void locate_point_data(C3dCheck& c) {
    const std::uintmax_t data_block = word_le(c.h + 16);
    if (data_block == 0) c.bad("C3D header has no data start block");
    c.data_at = (data_block - 1) * 512;
    const double scale = c.value("POINT", "SCALE", -1.0);
    const std::uintmax_t per_point = c.prm.chained_count("POINT", "SCALE") <= 1 && scale < 0 ? 16 : 8;
    c.per_frame = c.points * per_point + c.analogs * c.sub * 2;
}

// ezc3d indexes the analog scale and offset lists by channel; lists too
// short for the channels keep the file readable, with a warning.
void check_analog_lists(C3dCheck& c) {
    const std::uintmax_t analogs = c.analogs;
    C3dFileCheck& out = c.out;
    if (analogs > 0 && c.sub > 0) {
        const bool shadow = c.prm.group_id("SHADOW") != 0;
        const std::uintmax_t scales = c.prm.chained_count("ANALOG", "SCALE");
        const std::uintmax_t offsets = c.prm.chained_count("ANALOG", "OFFSET");
        auto misfit = [&](const char* name, std::uintmax_t n) {
            if (out.analog_misfit.empty())
                out.analog_misfit = std::string("C3D ANALOG:") + name + " has " + std::to_string(n) + " values for " +
                                    std::to_string(analogs) + " analog channels";
        };
        if (!(shadow && scales == 0) && scales < analogs) misfit("SCALE", scales);
        if (!(shadow && offsets == 0) && offsets < analogs) misfit("OFFSET", offsets);
    }
    if (!out.analog_misfit.empty())
        out.warnings.push_back(out.analog_misfit + "; the points are read (the analog samples are skipped)");
}

// One frame short of the count is read (check_whole_frames); the exact
// count is known only once ezc3d has read the parameters.
void check_point_data_length(const C3dCheck& c) {
    const std::uintmax_t size = c.size, data_at = c.data_at, per_frame = c.per_frame;
    const std::uintmax_t shown = c.counted ? c.frames : 1;
    const std::uintmax_t needed = shown > 1 ? shown - 1 : shown;
    if (data_at > size || (size - data_at) / per_frame < needed)
        c.bad("truncated C3D: " + std::to_string(shown) + " frames of " + std::to_string(c.points) + " points and " +
              std::to_string(c.analogs) + "x" + std::to_string(c.sub) + " analog samples need at least " +
              std::to_string(data_at + needed * per_frame) + " bytes but the file has " + std::to_string(size) +
              " bytes");
}

// The rotation data: their channels and rate ratio in range, and every
// frame of them in the file.
void check_rotation_data(const C3dCheck& c) {
    const std::uintmax_t size = c.size, frames = c.frames;
    const std::uintmax_t rot_block = static_cast<std::uintmax_t>(std::max(0.0, c.value("ROTATION", "DATA_START", 0.0)));
    const double rot_used = c.value("ROTATION", "USED", 0.0);
    double ratio = c.value("ROTATION", "RATIO", -1.0);
    if (!c.prm.find("ROTATION", "RATIO")) {
        // ezc3d divides by the header rate after taking POINT:RATE into it.
        const double frame_rate =
                c.point_rate != 0.0 && static_cast<int>(c.point_rate * 10000) != static_cast<int>(c.header_rate * 10000)
                        ? c.point_rate
                        : c.header_rate;
        const double rate = c.value("ROTATION", "RATE", 0.0);
        ratio = frame_rate > 0.0 ? rate / frame_rate : -1.0;
    }
    if (!(rot_used >= 0.0 && rot_used <= 65535.0 && ratio >= 0.0 && ratio <= 65535.0))
        c.bad("C3D ROTATION:USED or its rate ratio is out of range");
    const std::uintmax_t per_rot_frame =
            static_cast<std::uintmax_t>(rot_used) * static_cast<std::uintmax_t>(ratio) * 64;
    const std::uintmax_t rot_at = rot_block > 0 ? (rot_block - 1) * 512 : 0;
    if (per_rot_frame > 0 && (rot_at > size || (size - rot_at) / per_rot_frame < frames))
        c.bad("truncated C3D: the rotation data of " + std::to_string(frames) + " frames lie past the end of the file");
}

// Checks a C3D file before ezc3d reads it, so that a truncated or hostile
// file is refused with a clear message instead of being read past its end or
// driving ezc3d into huge allocations, out-of-range indexing or undefined
// float-to-integer casts. ezc3d takes the frame, point and analog counts
// from the parameters where they disagree with the header, so the checks use
// the counts it will use. What does not stop the points from being read (a
// frame short of the count, analog parameters that do not fit) is returned.
C3dFileCheck check_c3d_file(const std::string& path) {
    C3dCheck c(path);
    read_c3d_header_and_parameters(c);
    check_single_values(c);
    check_c3d_rates(c);
    count_points_and_analogs(c);
    count_c3d_frames(c);
    locate_point_data(c);
    check_analog_lists(c);
    check_point_data_length(c);
    if (c.rotations) check_rotation_data(c);
    return std::move(c.out);
}

// The POINT parameters that list the labels of points that are model
// outputs, not markers (Vicon's models store their angles, forces, moments
// and powers as points).
constexpr const char* kComputedPointLists[] = {"ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS", "REACTIONS"};

// The labels of computed points, each with the first list that names it.
std::map<std::string, std::string> computed_point_labels(const ezc3d::c3d& c3d) {
    std::map<std::string, std::string> out;
    const auto& point = c3d.parameters().group("POINT");
    for (const char* key : kComputedPointLists) {
        if (!point.isParameter(key)) continue;
        const auto& prm = point.parameter(key);
        if (prm.type() != ezc3d::DATA_TYPE::CHAR) continue;
        for (const std::string& v : prm.valuesAsString()) {
            const std::string s(detail::trim(v));
            if (!s.empty()) out.emplace(s, key);
        }
    }
    return out;
}

// POINT:UNITS as written, trimmed ("" when missing or empty).
std::string point_units(const ezc3d::c3d& c3d) {
    const auto& point = c3d.parameters().group("POINT");
    if (!point.isParameter("UNITS")) return "";
    const auto& prm = point.parameter("UNITS");
    if (prm.type() != ezc3d::DATA_TYPE::CHAR || prm.valuesAsString().empty()) return "";
    return std::string(detail::trim(prm.valuesAsString()[0]));
}

// The unit a C3D's POINT:UNITS names. The C3D standard gives it 4
// characters and mm as its default, so vendors cut longer words short
// ("mete" for meters): a missing one is mm, and 3 or 4 letters that begin
// a unit's spelled-out name are that unit, each with a warning.
// \throws FormatError naming the file when it names no unit.
std::string c3d_units(const std::string& raw, const std::string& path, std::vector<std::string>& warnings) {
    if (raw.empty()) {
        warnings.push_back("no POINT:UNITS; read as mm, the C3D default");
        return "mm";
    }
    try {
        return normalize_units(raw);
    } catch (const std::invalid_argument& e) {
        std::string word;
        for (char c : raw) word += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
        const std::pair<const char*, const char*> spelled[] = {{"millimeters", "mm"}, {"millimetres", "mm"},
                                                               {"centimeters", "cm"}, {"centimetres", "cm"},
                                                               {"meters", "m"},       {"metres", "m"}};
        for (const auto& [name, unit] : spelled) {
            if (word.size() >= 3 && word.size() <= 4 && std::string(name).rfind(word, 0) == 0) {
                warnings.push_back("POINT:UNITS '" + raw + "' read as " + unit + " ('" + name + "' cut short)");
                return unit;
            }
        }
        throw FormatError(path + ": POINT:UNITS: " + e.what());
    }
}

// What ezc3d leaves wrong in the header of our own temporary file. Its
// setFirstFrame moves only the first frame, so the last frame word would
// still say num_frames (1-based) and other readers would see too few frames:
// word 5 becomes first + frames, 1-based, capped at 0xFFFF as the C3D
// standard asks (POINT:FRAMES then holds the count). And it writes the
// scale (words 7-8) as -1 whatever POINT:SCALE says: it becomes POINT:SCALE,
// -scale as an Intel float.
void finish_header(const std::string& path, long first_frame, std::size_t frames, double scale) {
    if (frames == 0) return;
    const std::size_t last = std::min<std::size_t>(static_cast<std::size_t>(first_frame) + frames, 0xFFFF);
    std::fstream f(path, std::ios::binary | std::ios::in | std::ios::out);
    if (!f) throw IoError("cannot reopen '" + path + "' to finish its header");
    const unsigned char w[2] = {static_cast<unsigned char>(last & 0xFF), static_cast<unsigned char>(last >> 8)};
    f.seekp(8);
    f.write(reinterpret_cast<const char*>(w), 2);
    const float s = static_cast<float>(-scale);
    unsigned char b[4];
    std::memcpy(b, &s, sizeof b);
    f.seekp(12);
    f.write(reinterpret_cast<const char*>(b), sizeof b);
    if (!f) throw IoError("cannot finish the header of '" + path + "'");
}

// --- reading ------------------------------------------------------------------

// ezc3d's view of a file's header and parameters, read exactly as
// ezc3d::c3d(path) reads them before the data section (ezc3d's own Header
// and Parameters readers, then its updateHeader), but without reading the
// data. finish() then does what ezc3d::c3d(path) does after the data.
class C3dLayout : public ezc3d::c3d {
public:
    explicit C3dLayout(const std::string& path) {
        _filePath = path;
        std::fstream stream(path, std::ios::in | std::ios::binary);
        if (!stream.is_open()) throw std::ios_base::failure("The c3d file could not be opened, please verify the path");
        _header = std::make_shared<ezc3d::Header>(*this, stream);
        _parameters = std::make_shared<ezc3d::ParametersNS::Parameters>(*this, stream);
        updateHeader();
    }

    // ezc3d's updateParameters after reading `frames` frames. It looks at
    // the data only for the number of frames (POINT:FRAMES, then the
    // header's last frame, neither of which the reader uses) and for the
    // shape of the first frame (points, analog subframes and channels), so
    // one empty frame of that shape stands in for the frames.
    void finish(std::size_t frames) {
        if (frames > 0) {
            ezc3d::DataNS::Points3dNS::Points points(header().nb3dPoints());
            ezc3d::DataNS::AnalogsNS::Analogs analogs;
            analogs.nbSubframes(header().nbAnalogByFrame());
            for (std::size_t k = 0; k < header().nbAnalogByFrame(); ++k)
                analogs.subframe(k).nbChannels(header().nbAnalogs());
            ezc3d::DataNS::Frame frame;
            frame.add(points, analogs);
            _data = std::make_shared<ezc3d::DataNS::Data>();
            _data->frame(frame);
        }
        updateParameters();
    }
};

// How many frames ezc3d reads (ezc3d::DataNS::Data): the header's count
// after updateHeader has taken POINT:FRAMES into it (int16, or byte; a
// negative value is read as uint16, so -1 is 65535; ezc3d refuses a float
// POINT:FRAMES), and without rotation data 65535 means "to the end of the
// file". That is how files past 65535 frames say so: ezc3d writes them with
// POINT:FRAMES -1 and a header last frame of 65535 (Vicon likewise), and
// reads every whole frame up to the end of the file. A header last frame
// before the first frame wraps around and also reads to the end; 0 frames
// (last = first - 1) reads none. TRIAL:ACTUAL_END_FIELD plays no part.
struct C3dFrameCount {
    std::size_t frames = 0;  // the count, when !to_end
    bool to_end = false;
};

C3dFrameCount c3d_frame_count(const ezc3d::Header& header) {
    C3dFrameCount out;
    out.frames = header.nbFrames();
    // No header count (at most 65535 - 0 + 1) is larger unless it wrapped.
    out.to_end = (out.frames == 0xFFFF && !header.hasRotationalData()) || out.frames > 0x10000;
    return out;
}

// ezc3d reads what the file holds and stops at its end without a word.
// Where the header and POINT:FRAMES give a count, one frame fewer is read
// with a warning (some writers count one frame too many, or cut the last
// one short); fewer still is a truncated file. (check_c3d_file refuses most
// of these up front, from the fewest bytes a frame can take; this is exact.)
void check_whole_frames(const std::string& path, const C3dFrameCount& count, std::size_t frames,
                        std::vector<std::string>& warnings) {
    if (count.to_end || frames >= count.frames) return;
    const std::string what = "the header and POINT:FRAMES give " + std::to_string(count.frames) +
                             " frames but the data section holds " + std::to_string(frames) + " whole frames";
    if (frames + 1 < count.frames) throw FormatError(path + ": truncated C3D: " + what);
    warnings.push_back(what + " (its last frame is missing or cut short); read " + std::to_string(frames));
}

// The point labels both paths keep (trimmed, model outputs dropped unless
// asked for, duplicates renamed) and the metadata, from ezc3d's parameters.
struct C3dLabels {
    std::vector<std::string> labels;  // POINT:LABELS, LABELS2 ... as ezc3d gives them
    std::vector<std::size_t> keep;    // the points kept, by index
    std::vector<std::string> names;   // their names, trimmed and unique
    std::string units;                // as written ("" when missing)
    double rate = 0.0;
    std::vector<std::string> warnings;
};

// Drops the points that are model outputs unless `computed_points`, and
// says how many there are by list.
void leave_out_computed_points(const ezc3d::c3d& c3d, bool computed_points, C3dLabels& lab) {
    const std::map<std::string, std::string> computed = computed_point_labels(c3d);
    std::map<std::string, std::size_t> by_list;
    std::size_t n = 0;
    std::vector<std::size_t> keep;
    std::vector<std::string> names;
    for (std::size_t j = 0; j < lab.keep.size(); ++j) {
        const auto it = computed.find(lab.names[j]);
        if (it != computed.end()) {
            ++by_list[it->second];
            ++n;
            if (!computed_points) continue;
        }
        keep.push_back(lab.keep[j]);
        names.push_back(lab.names[j]);
    }
    if (n == 0) return;
    std::string lists;
    for (const char* key : kComputedPointLists) {
        const auto it = by_list.find(key);
        if (it == by_list.end()) continue;
        lists += (lists.empty() ? "POINT:" : ", ") + it->first + " " + std::to_string(it->second);
    }
    lab.warnings.push_back(std::to_string(n) + " points are model outputs, not markers (" + lists +
                           (computed_points ? "): kept as markers (computed_points)"
                                            : "): left out; read with computed_points=True to keep "
                                              "them"));
    lab.keep = std::move(keep);
    lab.names = std::move(names);
}

// A label that names several points keeps its name on the first; the later
// ones become LABEL#2, LABEL#3 ... (the lowest number no other label has),
// in point order, so a file reads the same way every time. ("*12#2" is
// still an unlabeled fragment's name; points without a name stay so.)
void rename_duplicate_labels(C3dLabels& lab) {
    std::set<std::string> taken(lab.names.begin(), lab.names.end());
    std::set<std::string> seen;
    std::string renamed;
    std::size_t n_renamed = 0;
    constexpr std::size_t kListed = 5;  // a warning is one line
    for (std::size_t j = 0; j < lab.names.size(); ++j) {
        std::string& n = lab.names[j];
        if (n.empty() || seen.insert(n).second) continue;
        int k = 2;
        while (taken.count(n + "#" + std::to_string(k))) ++k;
        const std::string unique = n + "#" + std::to_string(k);
        taken.insert(unique);
        if (++n_renamed <= kListed)
            renamed += (renamed.empty() ? "" : ", ") +
                       ("'" + n + "' (point " + std::to_string(lab.keep[j] + 1) + ") as '" + unique + "'");
        n = unique;
    }
    if (n_renamed == 0) return;
    if (n_renamed > kListed) renamed += " and " + std::to_string(n_renamed - kListed) + " more";
    lab.warnings.push_back("POINT:LABELS names several points the same; renamed " + renamed);
}

C3dLabels c3d_labels(const ezc3d::c3d& c3d, const std::string& path, std::size_t npts, bool computed_points) {
    C3dLabels out;
    try {
        out.labels = c3d.pointNames();
        out.units = point_units(c3d);
        out.rate = c3d.header().frameRate();
    } catch (const std::exception& e) {
        throw FormatError(path + ": malformed C3D parameters: " + e.what());
    }
    // POINT:USED counts the points in a frame; labels past them name no
    // data, and points past the labels have no name.
    if (out.labels.size() > npts)
        out.warnings.push_back("POINT:LABELS has " + std::to_string(out.labels.size()) + " labels for the " +
                               std::to_string(npts) + " points of POINT:USED; the last " +
                               std::to_string(out.labels.size() - npts) + " are ignored");
    else if (out.labels.size() < npts)
        out.warnings.push_back("POINT:USED gives " + std::to_string(npts) + " points but POINT:LABELS names " +
                               std::to_string(out.labels.size()) + "; the " + std::to_string(npts - out.labels.size()) +
                               " points without a label are left out");
    // Labels are made UTF-8 before duplicates are renamed: two labels whose
    // bytes differ can read as the same name.
    bool converted = false;
    for (std::size_t i = 0; i < std::min(npts, out.labels.size()); ++i) {
        out.keep.push_back(i);
        converted |= !detail::is_valid_utf8(out.labels[i]);
        out.names.emplace_back(detail::trim(detail::to_utf8_name(out.labels[i])));  // as the text readers trim names
    }
    if (converted)
        out.warnings.push_back("POINT:LABELS holds labels that are not UTF-8; read as Windows-1252 (Latin-1)");
    leave_out_computed_points(c3d, computed_points, out);
    if (out.names.empty())
        throw FormatError(path +
                          ": C3D file has no point labels (POINT:LABELS is empty or "
                          "names only model outputs such as angles; computed_points keeps those)");
    rename_duplicate_labels(out);
    return out;
}

// As the text readers refuse a file without data rows (a take without
// frames cannot be written as CSV or TRC and read back).
void check_frames_read(std::size_t frames, const std::string& path) {
    if (frames == 0) throw FormatError(path + ": C3D file has no frames of point data");
}

// The take's units from POINT:UNITS (with check_rate, in the order of both paths).
std::string check_rate_and_units(C3dLabels& lab, const std::string& path) {
    if (!(lab.rate > 0.0)) throw FormatError(path + ": C3D frame rate is not positive");
    return c3d_units(lab.units, path, lab.warnings);
}

// What both paths found unusual, in the order they found it, on the take.
void add_warnings(Take& take, const std::vector<std::string>& file, const std::vector<std::string>& frames,
                  const C3dLabels& lab) {
    for (const auto* list : {&file, &frames, &lab.warnings})
        for (const std::string& w : *list) take.add_warning(w);
}

// Where one kept point lies in a frame of the data section, how ezc3d
// decodes it, and where it goes in the take.
struct PointSlot {
    std::size_t offset = 0;  // bytes from the start of the frame
    double scale = 0.0;      // its POINT:SCALE value
    bool is_float = false;   // scale < 0: four floats, else four int16 words
    unsigned proc = 84;      // the floats' format: 84 Intel, 85 DEC
    bool labeled = false;    // a marker, else an unlabeled fragment
    std::size_t index = 0;   // its marker or fragment index
};

// ezc3d's int16 word (c3d::readInt: two's complement, Intel order).
inline double int_word(const unsigned char* b) {
    const int w = b[0] | (b[1] << 8);
    return static_cast<float>(w > 0x7FFF ? w - 0x10000 : w);
}

// A point's fourth word as the C3D format lays it out (c3d.org, The C3D File
// Format User Guide: "3D Data - Floating-point Format", "Notes for
// programmers - Integer 3D Data"): a signed 16-bit integer, stored as a float
// in float files; negative, the point is invalid; else the low byte is the
// residual in |POINT:SCALE| steps (0: computed, not measured) and bits 8 to
// 14 the cameras that saw the point. The vendors' files agree (the camera
// byte changes seldom and one bit at a time, the residual byte nearly every
// frame: README, File formats); ezc3d 1.7.2 reads the two bytes the other way
// round, so neither the residual nor the camera mask is taken from its objects.
struct PointWord {
    bool invalid = true;
    std::uint8_t residual = 0;
    std::uint8_t cameras = 0;
};

constexpr double kMaxPointWord = 2147483647.0;

PointWord split_point_word(long word) {
    PointWord w;
    w.invalid = word < 0;
    if (!w.invalid) {
        w.residual = static_cast<std::uint8_t>(word & 0xFF);
        w.cameras = static_cast<std::uint8_t>((word >> 8) & 0x7F);
    }
    return w;
}

// The fourth word of a float point: the float made an integer (to the
// nearest, as ezc3d does; a value past any integer has no bits to give).
PointWord float_point_word(float v) {
    if (v < 0) return PointWord{};
    return split_point_word(v < kMaxPointWord ? std::lround(v) : 0);
}

// The fourth word of an integer point: int16, Intel order (DEC's integers are alike).
PointWord int_point_word(const unsigned char* b) {
    const int w = b[0] | (b[1] << 8);
    return split_point_word(w > 0x7FFF ? w - 0x10000 : w);
}

// The four floats of a float point, from the processor's format.
void point_floats(const unsigned char* b, unsigned proc, float* v) {
    if (proc == 84) {
        std::memcpy(v, b, 4 * sizeof(float));
    } else {
        for (int k = 0; k < 4; ++k) v[k] = static_cast<float>(c3d_float(b + 4 * k, proc));
    }
}

// The fourth word of the point at `b`.
PointWord point_word(const unsigned char* b, const PointSlot& s) {
    if (!s.is_float) return int_point_word(b + 6);
    float v[4];
    point_floats(b, s.proc, v);
    return float_point_word(v[3]);
}

// One point as ezc3d::DataNS::Points3dNS::Point's constructor decodes its
// position for an Intel or DEC file, with the reader's rule for a gap on
// top, and its fourth word as the C3D format has it (PointWord): position,
// residual (take units) and camera mask, or NaN, -1 and 0.
inline void decode_point(const unsigned char* b, const PointSlot& s, double* xyz, double& res, std::uint8_t& cameras) {
    double x, y, z;
    PointWord w;
    if (s.is_float) {
        float v[4];
        point_floats(b, s.proc, v);
        x = v[0];
        y = v[1];
        z = v[2];
        w = float_point_word(v[3]);
    } else {
        // int16 x, y, z times the scale.
        x = int_word(b) * s.scale;
        y = int_word(b + 2) * s.scale;
        z = int_word(b + 4) * s.scale;
        w = int_point_word(b + 6);
    }
    // ezc3d makes an invalid point NaN; the rule below covers it.
    const bool gap = w.invalid || (x == 0.0 && y == 0.0 && z == 0.0) || !std::isfinite(x) || !std::isfinite(y) ||
                     !std::isfinite(z);
    xyz[0] = gap ? kNaN : x;
    xyz[1] = gap ? kNaN : y;
    xyz[2] = gap ? kNaN : z;
    res = gap ? -1.0 : w.residual * std::abs(s.scale);
    cameras = gap ? 0 : w.cameras;
}

// The POINT:SCALE values, from what ezc3d::DataNS::Data builds before it
// reads (and throws where it throws), but for the analogs' parameters,
// which the points do not need and which ezc3d would index past their end.
std::vector<double> point_scale_factors(C3dLayout& layout, const std::string& path, const C3dFileCheck& checked) {
    std::vector<double> scales;
    try {
        scales = ezc3d::DataNS::Points3dNS::Info(layout).scaleFactors();
        if (checked.analog_misfit.empty()) {
            const ezc3d::DataNS::AnalogsNS::Info analogs(layout);
        }
        const ezc3d::DataNS::RotationNS::Info rotations(layout);
    } catch (const std::exception& e) {
        throw FormatError(path + ": cannot read C3D: " + e.what());
    }
    if (scales.empty()) throw FormatError(path + ": C3D parameter POINT:SCALE has no value");
    return scales;
}

// Where each point starts in a frame of the data section, and the frame's
// length in bytes.
struct C3dFrameBytes {
    std::vector<std::size_t> offsets;
    std::size_t stride = 0;
};

// A frame: each point (its own POINT:SCALE value if the list is long
// enough, else the first), then the analog subframes: channels of float or
// int16 samples as the header's scale factor is negative or not.
C3dFrameBytes c3d_frame_bytes(const ezc3d::Header& header, const std::vector<double>& scales,
                              const C3dFileCheck& checked) {
    const std::size_t npts = header.nb3dPoints();
    C3dFrameBytes out;
    out.offsets.resize(npts);
    std::size_t stride = 0;
    for (std::size_t i = 0; i < npts; ++i) {
        out.offsets[i] = stride;
        stride += (scales.size() < i + 1 ? scales[0] : scales[i]) < 0 ? 16 : 8;
    }
    const std::size_t analog_samples = checked.analog_samples_per_frame != 0
                                               ? static_cast<std::size_t>(checked.analog_samples_per_frame)
                                               : header.nbAnalogByFrame();
    stride += analog_samples * header.nbAnalogs() * (header.scaleFactor() < 0 ? 4 : 2);
    out.stride = stride;
    return out;
}

// The frames read, with `in` opened on the file: ezc3d starts at the
// header's data-start block (POINT:DATA_START is only written, never read)
// and reads whole frames to its count or to the end of the file, whichever
// comes first.
std::size_t frames_to_read(const std::string& path, const ezc3d::Header& header, std::size_t stride,
                           const C3dFrameCount& count, std::ifstream& in, std::uintmax_t& data_at) {
    data_at = static_cast<std::uintmax_t>(header.dataStart() - 1) * 512;
    in.open(path, std::ios::binary);
    if (!in) throw IoError("cannot open '" + path + "' for reading");
    std::error_code ec;
    const std::uintmax_t size = std::filesystem::file_size(path, ec);
    if (ec) throw IoError("cannot stat '" + path + "': " + ec.message());
    const std::uintmax_t whole = size > data_at ? (size - data_at) / stride : 0;
    return static_cast<std::size_t>(count.to_end ? whole : std::min<std::uintmax_t>(whole, count.frames));
}

// The kept points as TakeBuilder::build makes them: unlabeled points ("*12"
// or no name) become fragments, named in `fragments`, the others markers.
std::vector<PointSlot> point_slots(const C3dLabels& lab, const std::vector<std::size_t>& offsets,
                                   const std::vector<double>& scales, unsigned proc, std::vector<std::string>& markers,
                                   std::vector<std::string>& fragments) {
    std::vector<PointSlot> slots;
    for (std::size_t j = 0; j < lab.keep.size(); ++j) {
        PointSlot s;
        const std::size_t i = lab.keep[j];
        s.offset = offsets[i];
        s.scale = scales.size() < i + 1 ? scales[0] : scales[i];
        s.is_float = s.scale < 0;
        s.proc = proc;
        const std::string& n = lab.names[j];
        s.labeled = !n.empty() && !detail::is_unlabeled_name(n);
        s.index = s.labeled ? markers.size() : fragments.size();
        (s.labeled ? markers : fragments).push_back(n);
        slots.push_back(s);
    }
    return slots;
}

// Reads `frames` frames of `stride` bytes from `data_at` in blocks of about
// 8 MB and calls fn(f, frame bytes) for each.
template <class Fn>
void for_each_frame(std::ifstream& in, const std::string& path, std::uintmax_t data_at, std::size_t stride,
                    std::size_t frames, Fn fn) {
    const std::size_t block_frames = std::max<std::size_t>(1, (std::size_t{8} << 20) / stride);
    std::vector<unsigned char> block(std::min(block_frames, frames) * stride);
    in.seekg(static_cast<std::streamoff>(data_at));
    for (std::size_t f0 = 0; f0 < frames; f0 += block_frames) {
        const std::size_t n = std::min(block_frames, frames - f0);
        if (!in.read(reinterpret_cast<char*>(block.data()), static_cast<std::streamsize>(n * stride)))
            throw FormatError(path + ": truncated C3D: the data section ends within frame " +
                              std::to_string(f0 + static_cast<std::size_t>(in.gcount()) / stride) +
                              " (the file changed while it was read?)");
        for (std::size_t k = 0; k < n; ++k) fn(f0 + k, block.data() + k * stride);
    }
}

// Decodes each frame's points: markers straight into the take (residuals
// and camera masks for every marker), fragments into `frag`.
void decode_point_blocks(std::ifstream& in, const std::string& path, std::uintmax_t data_at, std::size_t stride,
                         std::size_t frames, const std::vector<PointSlot>& slots, std::size_t m, Take& take,
                         detail::FragmentCollector& frag) {
    double* pos = take.positions_data();
    double* res = take.residuals().data();
    std::uint8_t* cameras = take.camera_masks().data();
    std::uint8_t* flags = take.flags().data();
    double unused = 0.0;
    std::uint8_t unused_cameras = 0;
    for_each_frame(in, path, data_at, stride, frames, [&](std::size_t f, const unsigned char* frame) {
        for (const PointSlot& s : slots) {
            if (s.labeled) {
                const std::size_t at = f * m + s.index;
                decode_point(frame + s.offset, s, pos + at * 3, res[at], cameras[at]);
                // Present samples are captured (TakeBuilder::build).
                flags[at] = std::isnan(pos[at * 3]) ? 0 : kCaptured;
            } else {
                double xyz[3];
                decode_point(frame + s.offset, s, xyz, unused, unused_cameras);
                frag.add(f, s.index, xyz);
            }
        }
    });
}

// The reference path: every frame through ezc3d::c3d's objects.
Take read_objects(const std::string& path, const C3dFileCheck& checked, bool computed_points) {
    // ezc3d reads the analog samples too, indexing their parameters by channel.
    if (!checked.analog_misfit.empty())
        throw FormatError(path + ": cannot read C3D through ezc3d's objects: " + checked.analog_misfit);
    if (checked.analog_samples_per_frame != 0)
        throw FormatError(path + ": cannot read C3D through ezc3d's objects, which step over " +
                          "floor(ANALOG:RATE / POINT:RATE) analog samples per frame instead of the header's " +
                          std::to_string(checked.analog_samples_per_frame));
    std::unique_ptr<ezc3d::c3d> c3d;
    C3dFrameCount count;
    try {
        c3d = std::make_unique<ezc3d::c3d>(path);
        // The count ezc3d went by (its header now holds the frames it read).
        count = c3d_frame_count(C3dLayout(path).header());
    } catch (const std::exception& e) {
        throw FormatError(path + ": cannot read C3D: " + e.what());
    }
    const std::size_t frames = c3d->data().nbFrames();
    std::vector<std::string> short_count;
    check_whole_frames(path, count, frames, short_count);
    const std::size_t npts = c3d->header().nb3dPoints();
    C3dLabels lab = c3d_labels(*c3d, path, npts, computed_points);
    check_frames_read(frames, path);
    detail::TakeBuilder builder(lab.names, path);
    builder.reserve(frames);
    const std::vector<std::size_t>& keep = lab.keep;
    std::vector<double> row(keep.size() * 3), res(keep.size());
    std::vector<std::uint8_t> cameras(keep.size());
    // ezc3d's objects give the positions and which points are valid; the
    // residuals and camera masks are the file's words (PointWord).
    const std::vector<double> scales = ezc3d::DataNS::Points3dNS::Info(*c3d).scaleFactors();
    const C3dFrameBytes bytes = c3d_frame_bytes(c3d->header(), scales, checked);
    const unsigned proc = c3d->parameters().processorType() == ezc3d::PROCESSOR_TYPE::DEC ? 85 : 84;
    std::vector<std::string> markers, fragments;
    const std::vector<PointSlot> slots = point_slots(lab, bytes.offsets, scales, proc, markers, fragments);
    std::ifstream in;
    std::uintmax_t data_at = 0;
    if (frames_to_read(path, c3d->header(), bytes.stride, count, in, data_at) < frames)
        throw FormatError(path + ": ezc3d read more frames than the data section holds");
    for_each_frame(in, path, data_at, bytes.stride, frames, [&](std::size_t f, const unsigned char* frame) {
        const auto& pts = c3d->data().frame(f).points();
        if (pts.nbPoints() < npts)
            throw FormatError(path + ": frame " + std::to_string(f) + " has " + std::to_string(pts.nbPoints()) +
                              " points, expected " + std::to_string(npts));
        for (std::size_t j = 0; j < keep.size(); ++j) {
            const auto& p = pts.point(keep[j]);
            const double x = p.x(), y = p.y(), z = p.z();
            const bool gap = !(p.residual() >= 0.0) || (x == 0.0 && y == 0.0 && z == 0.0) || !std::isfinite(x) ||
                             !std::isfinite(y) || !std::isfinite(z);
            const PointWord w = point_word(frame + slots[j].offset, slots[j]);
            row[j * 3] = gap ? kNaN : x;
            row[j * 3 + 1] = gap ? kNaN : y;
            row[j * 3 + 2] = gap ? kNaN : z;
            res[j] = gap ? -1.0 : w.residual * std::abs(slots[j].scale);
            cameras[j] = gap ? 0 : w.cameras;
        }
        builder.add_frame(row.data());
        builder.add_residuals(res.data());
        builder.add_camera_masks(cameras.data());
    });
    const std::string units = check_rate_and_units(lab, path);
    Take take = builder.build(lab.rate, units, static_cast<long>(c3d->header().firstFrame()));
    take.set_residual_scale(std::abs(scales[0]));
    add_warnings(take, checked.warnings, short_count, lab);
    restore_flags(take, c3d->parameters(), path);
    return take;
}

// The fast path for Intel and DEC files without rotation data: ezc3d reads the
// header and parameters (C3dLayout), the data section is read here in
// blocks of frames straight into the take. Gives what read_objects gives.
Take read_blocks(const std::string& path, C3dLayout& layout, const C3dFrameCount& count, const C3dFileCheck& checked,
                 bool computed_points) {
    const ezc3d::Header& header = layout.header();
    const std::size_t npts = header.nb3dPoints();
    const unsigned proc = layout.parameters().processorType() == ezc3d::PROCESSOR_TYPE::DEC ? 85 : 84;
    const std::vector<double> scales = point_scale_factors(layout, path, checked);
    const C3dFrameBytes bytes = c3d_frame_bytes(header, scales, checked);
    const std::size_t stride = bytes.stride;
    std::ifstream in;
    std::uintmax_t data_at = 0;
    const std::size_t frames = frames_to_read(path, header, stride, count, in, data_at);
    try {
        layout.finish(frames);
    } catch (const std::exception& e) {
        throw FormatError(path + ": cannot read C3D: " + e.what());
    }
    std::vector<std::string> short_count;
    check_whole_frames(path, count, frames, short_count);
    C3dLabels lab = c3d_labels(layout, path, npts, computed_points);
    check_frames_read(frames, path);
    const detail::TakeBuilder name_check(lab.names, path);  // duplicate names, as read_objects
    const std::string units = check_rate_and_units(lab, path);

    std::vector<std::string> markers, fragments;
    const std::vector<PointSlot> slots = point_slots(lab, bytes.offsets, scales, proc, markers, fragments);
    Take take;
    try {
        take = Take(frames, markers, lab.rate, units, static_cast<long>(header.firstFrame()));
    } catch (const std::invalid_argument& e) {
        throw FormatError(path + ": " + e.what());
    }
    const std::size_t m = markers.size(), u = fragments.size();
    take.residuals().assign(frames * m, 0.0);
    take.camera_masks().assign(frames * m, 0);
    take.set_residual_scale(std::abs(scales[0]));
    detail::FragmentCollector frag(u);
    decode_point_blocks(in, path, data_at, stride, frames, slots, m, take, frag);
    try {
        frag.finish(take, fragments);
    } catch (const std::invalid_argument& e) {
        throw FormatError(path + ": " + e.what());
    }
    take.set_source_path(path);
    add_warnings(take, checked.warnings, short_count, lab);
    restore_flags(take, layout.parameters(), path);
    return take;
}

Take read_c3d_impl(const std::string& path, bool blocks, bool computed_points) {
    const C3dFileCheck checked = check_c3d_file(path);
    if (!blocks) return read_objects(path, checked, computed_points);
    std::unique_ptr<C3dLayout> layout;
    try {
        layout = std::make_unique<C3dLayout>(path);
    } catch (const std::exception& e) {
        throw FormatError(path + ": cannot read C3D: " + e.what());
    }
    // Rotation data stay with ezc3d's objects: rare, and not worth a second
    // decoder for their layout. (check_c3d_file refuses MIPS files.)
    if (layout->header().hasRotationalData()) return read_objects(path, checked, computed_points);
    return read_blocks(path, *layout, c3d_frame_count(layout->header()), checked, computed_points);
}

// --- writing ------------------------------------------------------------------

// The |POINT:SCALE| a take is written with: the step of its residuals as
// read (so that each residual gets its byte back), else as the C3D format
// asks, the largest coordinate / 32000 (1 when nothing is present), as a
// float, the way it is stored.
double output_point_scale(const Take& take) {
    double s = take.residual_scale();
    if (!(s > 0.0)) {
        double largest = 0.0;
        for (double v : take.positions())
            if (std::isfinite(v)) largest = std::max(largest, std::abs(v));
        for (std::size_t u = 0; u < take.num_unlabeled(); ++u) {
            const Take::Span sp = take.unlabeled_span(u);
            for (std::size_t k = 0; k < 3 * sp.length; ++k)
                if (std::isfinite(sp.xyz[k])) largest = std::max(largest, std::abs(sp.xyz[k]));
        }
        s = largest > 0.0 ? largest / 32000.0 : 1.0;
    }
    const auto f = static_cast<float>(s);
    return f > 0.0f && std::isfinite(f) ? f : 1.0;
}

// The residual byte a measured sample gets when the take recorded none
// (a fragment's sample, or a take from CSV or TRC): one |POINT:SCALE|
// step, the least that still reads as measured.
constexpr std::uint32_t kUnrecordedResidual = 1;

// The fourth word of a present sample, the C3D format's (PointWord): a
// filled sample is computed, 0. A measured one gets back the camera mask it
// was read with and its residual in steps of `scale` (the output
// |POINT:SCALE|): the byte it was read with when the scale is the one it was
// read with, else the nearest step from 1 (a measured residual stays
// measured) to 255; a residual read as 0 (computed in the source) stays 0,
// and none recorded (negative) is kUnrecordedResidual. One only smoothed by
// noise removal (kFiltered) stays measured, though the format would have it
// computed: a default clean smooths nearly every sample, and 0 on them all
// would hide the filled ones. ezc3d 1.7.2 reads the two bytes the other way
// round (Point.cpp: its residual is the camera mask times |POINT:SCALE|,
// its camera mask the residual's low seven bits); the c3d package, our
// reader and the vendors' files follow the format.
std::uint32_t residual_word(bool filled, double r, std::uint8_t cameras, double scale) {
    if (filled) return 0;
    std::uint32_t b = kUnrecordedResidual;
    if (r == 0.0)
        b = 0;
    else if (r > 0.0)
        b = static_cast<std::uint32_t>(std::clamp(std::round(r / scale), 1.0, 255.0));
    return (static_cast<std::uint32_t>(cameras & 0x7Fu) << 8) | b;
}

// The word of marker sample `at` (f * #M + j), or of a fragment's sample
// (at == npos: measured, with no residual and no camera mask).
std::uint32_t sample_word(const Take& take, std::size_t at, double scale) {
    if (at == std::string::npos) return residual_word(false, -1.0, 0, scale);
    const bool filled = take.flags().size() > at && (take.flags()[at] & kFilled);
    const double r = take.has_residuals() ? take.residuals()[at] : -1.0;
    return residual_word(filled, r, take.has_camera_masks() ? take.camera_masks()[at] : 0, scale);
}

// Appends the 3-D point data of `take` to the header and parameters that
// ezc3d wrote to `temp`, in blocks of frames, byte for byte as
// ezc3d::DataNS::Points3dNS::Point::write writes them for POINT:SCALE -1:
// a present sample as float x, y, z and float sample_word, a missing one as
// 0, 0, 0, -1.
void write_point_data(const Take& take, const std::string& temp, double scale) {
    std::fstream f(temp, std::ios::binary | std::ios::in | std::ios::out);
    if (!f) throw IoError("cannot reopen '" + temp + "' to write its data");
    unsigned char h[18];
    if (!f.read(reinterpret_cast<char*>(h), sizeof h)) throw IoError("cannot read back the header of '" + temp + "'");
    const std::uintmax_t data_at = static_cast<std::uintmax_t>(word_le(h + 16) - 1) * 512;
    f.seekg(0, std::ios::end);
    const auto written = static_cast<std::uintmax_t>(f.tellg());
    if (word_le(h + 16) == 0 || written != data_at)
        throw IoError("ezc3d wrote " + std::to_string(written) + " bytes before the data of '" + temp +
                      "', which should start at byte " + std::to_string(data_at));
    const std::size_t frames = take.num_frames(), m = take.num_markers(), u = take.num_unlabeled();
    const std::size_t stride = (m + u) * 16;
    const std::size_t block_frames = std::max<std::size_t>(1, (std::size_t{8} << 20) / stride);
    std::vector<unsigned char> block(std::min(block_frames, frames) * stride);
    const double* pos = take.positions_data();
    auto put = [](unsigned char* out, const double* xyz, std::uint32_t word) {
        float v[4] = {0.0f, 0.0f, 0.0f, -1.0f};  // a gap (residual -1)
        if (std::isfinite(xyz[0]) && std::isfinite(xyz[1]) && std::isfinite(xyz[2])) {
            v[0] = static_cast<float>(xyz[0]);
            v[1] = static_cast<float>(xyz[1]);
            v[2] = static_cast<float>(xyz[2]);
            v[3] = static_cast<float>(word);
        }
        std::memcpy(out, v, sizeof v);
    };
    f.seekp(static_cast<std::streamoff>(data_at));
    for (std::size_t f0 = 0; f0 < frames; f0 += block_frames) {
        const std::size_t n = std::min(block_frames, frames - f0);
        unsigned char* out = block.data();
        for (std::size_t fr = f0; fr < f0 + n; ++fr) {
            for (std::size_t j = 0; j < m; ++j, out += 16)
                put(out, pos + (fr * m + j) * 3, sample_word(take, fr * m + j, scale));
            const std::uint32_t fragment = sample_word(take, std::string::npos, scale);
            for (std::size_t j = 0; j < u; ++j, out += 16) put(out, take.unlabeled_at(fr, j).data(), fragment);
        }
        if (!f.write(reinterpret_cast<const char*>(block.data()), static_cast<std::streamsize>(n * stride)))
            throw IoError("write error while writing '" + temp + "' (disk full?)");
    }
    f.close();
    if (f.fail()) throw IoError("write error while writing '" + temp + "' (disk full?)");
}

// Whether the parameters ezc3d wrote to `temp` fit the section: ezc3d writes
// its length in blocks as one byte, which wraps past 255 blocks; the data
// start it writes in the header does not.
bool parameters_fit(const std::string& temp) {
    std::ifstream in(temp, std::ios::binary);
    unsigned char h[18], count = 0;
    if (!in.read(reinterpret_cast<char*>(h), sizeof h) || h[0] == 0)
        throw IoError("cannot read back the header of '" + temp + "'");
    in.seekg(static_cast<std::streamoff>((h[0] - 1) * 512 + 2));
    if (!in.read(reinterpret_cast<char*>(&count), 1))
        throw IoError("cannot read back the parameters of '" + temp + "'");
    return h[0] + count == word_le(h + 16);
}

void write_c3d_impl(const Take& take, const std::string& path, bool blocks) {
    const std::size_t m = take.num_markers();
    std::vector<std::string> names = take.names();
    for (auto& n : unlabeled_column_names(take)) names.push_back(std::move(n));
    // The reader trims labels and ezc3d ends them at a NUL.
    check_writable_names(names, path, "C3D", std::string_view("\0", 1), false);
    check_has_frames(take, path, "C3D");
    detail::AtomicFile file(path, take.source_path());
    if (take.first_frame() < 0)
        throw std::invalid_argument("cannot write '" + path + "': C3D frames start at 0 or later, first_frame is " +
                                    std::to_string(take.first_frame()));
    const double scale = output_point_scale(take);
    try {
        ezc3d::c3d c3d;
        ezc3d::ParametersNS::GroupNS::Parameter rate("RATE");
        rate.set(std::vector<double>{take.rate()}, {1});
        c3d.parameter("POINT", rate);
        c3d.point(names);
        if (blocks) {
            // What c3d.frames() below leaves in the header and parameters:
            // POINT:FRAMES (locked, as the one it replaces; ezc3d writes -1
            // past 65535) and, through updateHeader, the header's last frame.
            ezc3d::ParametersNS::GroupNS::Parameter count("FRAMES");
            count.set(take.num_frames());
            count.lock();
            c3d.parameter("POINT", count);
        } else {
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
                        const Eigen::Vector3d v = j < m ? Eigen::Vector3d(take.at(f, j)) : take.unlabeled_at(f, j - m);
                        // ezc3d writes int(residual / |POINT:SCALE|) * 256 + its seven
                        // camera bits (residual_word): our word's high byte goes in as its
                        // residual (half a step up, against the truncation), and the low
                        // byte as its camera mask, of which it keeps seven bits.
                        const std::uint32_t w = sample_word(take, j < m ? f * m + j : std::string::npos, scale);
                        p.set(v.x(), v.y(), v.z(), (static_cast<double>(w >> 8) + 0.5) * scale);
                        p.cameraMask(static_cast<int>(w & 0x7Fu));
                    }
                    pts.point(p, j);
                }
                ezc3d::DataNS::Frame frame;
                frame.add(pts);
                frames.push_back(std::move(frame));
            }
            c3d.frames(frames);
        }
        // POINT:UNITS only now: set before the points, ezc3d writes files
        // with 255 or more points that no reader (ezc3d included) accepts.
        ezc3d::ParametersNS::GroupNS::Parameter units("UNITS");
        units.set(std::vector<std::string>{take.units()}, {1});
        c3d.parameter("POINT", units);
        c3d.setFirstFrame(static_cast<std::size_t>(take.first_frame()));
        // Float data (negative); its magnitude is the residuals' step.
        ezc3d::ParametersNS::GroupNS::Parameter point_scale("SCALE");
        point_scale.set(std::vector<double>{-scale}, {1});
        c3d.parameter("POINT", point_scale);
        add_flag_parameters(take, c3d);
        const auto& written_scale = c3d.parameters().group("POINT").parameter("SCALE").valuesAsDouble();
        if (written_scale.size() != 1 || written_scale[0] != -scale)
            throw std::runtime_error("ezc3d's POINT:SCALE is not the " + std::to_string(-scale) + " set");
        c3d.write(file.temp_path());
        bool fits = parameters_fit(file.temp_path());
        if (!fits && c3d.parameters().isGroup("FACECAP")) {
            // The flags are the first thing to go: the residuals still mark the filled samples.
            c3d.remove("FACECAP");
            c3d.write(file.temp_path());
            fits = parameters_fit(file.temp_path());
        }
        if (!fits) throw IoError("its parameters take more than the 255 blocks of 512 bytes a C3D file allows");
        if (blocks) write_point_data(take, file.temp_path(), scale);
        finish_header(file.temp_path(), take.first_frame(), take.num_frames(), scale);
    } catch (const std::invalid_argument&) {
        throw;
    } catch (const std::exception& e) {
        throw IoError("cannot write C3D '" + path + "': " + e.what());
    }
    file.commit();
}

}  // namespace

Take read_c3d(const std::string& path, bool computed_points) { return read_c3d_impl(path, true, computed_points); }
Take read_c3d_objects(const std::string& path, bool computed_points) {
    return read_c3d_impl(path, false, computed_points);
}

void write_c3d(const Take& take, const std::string& path) { write_c3d_impl(take, path, true); }
void write_c3d_objects(const Take& take, const std::string& path) { write_c3d_impl(take, path, false); }

}  // namespace io
}  // namespace facecap_pcl
