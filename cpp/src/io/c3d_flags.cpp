// SPDX-License-Identifier: MIT
// facecap_pcl: the take's per-sample flags in a C3D parameter group of ours
// (the encoding: c3d_flags.h).
#include "c3d_flags.h"

#include <ezc3d/Group.h>
#include <ezc3d/Parameter.h>
#include <ezc3d/Parameters.h>
#include <ezc3d/ezc3d.h>

#include <algorithm>
#include <cmath>
#include <cstddef>

#include "facecap_pcl/take.h"

namespace facecap_pcl {
namespace io {
namespace {

constexpr unsigned kRunFlagShift = 12;
constexpr std::size_t kMaxRun = (std::size_t{1} << kRunFlagShift) - 1;
constexpr unsigned kKnownFlags = kCaptured | kLabeled | kFilled | kFiltered;
constexpr std::size_t kMaxDimension = 255;     // a C3D parameter's dimensions are bytes
constexpr double kMaxFlagFrames = 16777216.0;  // whole numbers a float holds exactly
const char* const kGroup = "FACECAP";

std::string flag_parameter_name(std::size_t k) { return k == 0 ? "FLAG_RUNS" : "FLAG_RUNS" + std::to_string(k + 1); }

// One parameter of words [at, at + n), padded with 0 to whole dimensions.
ezc3d::ParametersNS::GroupNS::Parameter flag_parameter(const std::vector<std::uint16_t>& words, std::size_t at,
                                                       std::size_t n, std::size_t k) {
    std::vector<std::size_t> dims{n};
    if (n > kMaxDimension) dims = {kMaxDimension, (n + kMaxDimension - 1) / kMaxDimension};
    std::vector<int> values(dims.size() == 1 ? n : dims[0] * dims[1], 0);
    // ezc3d writes an int's low 16 bits: the word as int16, two's complement.
    for (std::size_t i = 0; i < n; ++i) values[i] = static_cast<std::int16_t>(words[at + i]);
    ezc3d::ParametersNS::GroupNS::Parameter p(flag_parameter_name(k),
                                              "facecap_pcl sample flags: runs of (flags << 12) | frames");
    p.set(values, dims);
    return p;
}

// The words of FLAG_RUNS, FLAG_RUNS2, ... in order, or why they cannot be.
std::string flag_words(const ezc3d::ParametersNS::GroupNS::Group& group, std::vector<std::uint16_t>& words) {
    std::size_t k = 0;
    for (; group.isParameter(flag_parameter_name(k)); ++k) {
        const auto& p = group.parameter(flag_parameter_name(k));
        if (p.type() != ezc3d::DATA_TYPE::INT) return flag_parameter_name(k) + " is not of 16-bit integers";
        for (const int v : p.valuesAsInt()) words.push_back(static_cast<std::uint16_t>(v & 0xFFFF));
    }
    return k == 0 ? "it has no FLAG_RUNS" : "";
}

// The frames the runs were written for: FACECAP:FLAG_FRAMES, a float (whole
// numbers exact to 2^24), or 0 when it is not one.
std::size_t flag_frames(const ezc3d::ParametersNS::GroupNS::Group& group) {
    if (!group.isParameter("FLAG_FRAMES")) return 0;
    const auto& p = group.parameter("FLAG_FRAMES");
    if (p.type() != ezc3d::DATA_TYPE::FLOAT || p.valuesAsDouble().size() != 1) return 0;
    const double n = p.valuesAsDouble()[0];
    return n >= 1.0 && n <= kMaxFlagFrames && n == std::floor(n) ? static_cast<std::size_t>(n) : 0;
}

// Why `flags` do not fit `take`'s samples: flags on a missing one or none on a present one.
std::string presence_mismatch(const Take& take, const std::vector<std::uint8_t>& flags) {
    const std::size_t m = take.num_markers();
    for (std::size_t f = 0; f < take.num_frames(); ++f)
        for (std::size_t j = 0; j < m; ++j)
            if ((flags[f * m + j] != 0) != take.present(f, j))
                return "marker '" + take.names()[j] + "' at frame " + std::to_string(f) +
                       (take.present(f, j) ? " is present with no flags" : " is missing with flags");
    return "";
}

}  // namespace

std::vector<std::uint16_t> encode_flag_runs(const std::vector<std::uint8_t>& flags, std::size_t frames,
                                            std::size_t markers, std::size_t max_words) {
    std::vector<std::uint16_t> words;
    if (flags.size() != frames * markers) return words;
    for (std::size_t j = 0; j < markers; ++j) {
        for (std::size_t f = 0; f < frames;) {
            const unsigned v = flags[f * markers + j];
            if (v & ~kKnownFlags) return {};
            std::size_t run = 1;
            while (f + run < frames && run < kMaxRun && flags[(f + run) * markers + j] == v) ++run;
            if (words.size() == max_words) return {};
            words.push_back(static_cast<std::uint16_t>((v << kRunFlagShift) | run));
            f += run;
        }
    }
    return words;
}

std::string decode_flag_runs(const std::vector<std::uint16_t>& words, std::size_t frames, std::size_t markers,
                             std::vector<std::uint8_t>& flags, std::size_t keep) {
    keep = std::min(keep, frames);
    flags.assign(keep * markers, 0);
    std::size_t i = 0;
    for (std::size_t j = 0; j < markers; ++j) {
        for (std::size_t f = 0; f < frames;) {
            if (i == words.size()) return "the runs end within marker " + std::to_string(j);
            const std::size_t run = words[i] & kMaxRun;
            const auto v = static_cast<std::uint8_t>(words[i++] >> kRunFlagShift);
            if (run == 0) return "a run of no frames within marker " + std::to_string(j);
            if (f + run > frames) return "marker " + std::to_string(j) + "'s runs pass the last frame";
            for (std::size_t k = f; k < std::min(f + run, keep); ++k) flags[k * markers + j] = v;
            f += run;
        }
    }
    if (std::any_of(words.begin() + static_cast<std::ptrdiff_t>(i), words.end(), [](std::uint16_t w) { return w; }))
        return "runs past the last marker's";
    return "";
}

void add_flag_parameters(const Take& take, ezc3d::c3d& c3d) {
    if (static_cast<double>(take.num_frames()) > kMaxFlagFrames) return;
    const std::vector<std::uint16_t> words = encode_flag_runs(take.flags(), take.num_frames(), take.num_markers());
    if (words.empty()) return;
    ezc3d::ParametersNS::GroupNS::Parameter frames("FLAG_FRAMES", "frames the FLAG_RUNS describe");
    frames.set(std::vector<double>{static_cast<double>(take.num_frames())}, {1});
    c3d.parameter(kGroup, frames);
    for (std::size_t at = 0, k = 0; at < words.size(); at += kFlagWordsPerParameter, ++k)
        c3d.parameter(kGroup, flag_parameter(words, at, std::min(kFlagWordsPerParameter, words.size() - at), k));
}

void restore_flags(Take& take, const ezc3d::ParametersNS::Parameters& params, const std::string& path) {
    if (!params.isGroup(kGroup)) return;
    std::vector<std::uint16_t> words;
    std::vector<std::uint8_t> flags;
    const auto& group = params.group(kGroup);
    // A file cut short holds fewer frames than its runs describe.
    const std::size_t frames = flag_frames(group);
    std::string why = frames < take.num_frames() ? "no FLAG_FRAMES of at least the frames read" : "";
    if (why.empty()) why = flag_words(group, words);
    if (why.empty()) why = decode_flag_runs(words, frames, take.num_markers(), flags, take.num_frames());
    if (why.empty()) why = presence_mismatch(take, flags);
    if (!why.empty()) {
        take.add_warning(path + ": C3D group FACECAP ignored (" + why + "); the present samples read as captured");
        return;
    }
    take.flags() = std::move(flags);
}

}  // namespace io
}  // namespace facecap_pcl
