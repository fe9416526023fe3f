// SPDX-License-Identifier: MIT
// facecap_pcl: the take's per-sample flags in a C3D parameter group of ours.
//
// Group FACECAP: FLAG_FRAMES (a float), the frames written, and FLAG_RUNS,
// FLAG_RUNS2, ...: int16 words, read in that order as one list. For each marker in turn, its flags from the first
// frame to the last as runs: a word is (flags << 12) | length, the flags the
// four SampleFlag bits, the length 1 to 4095 frames (a longer run takes
// several words). Trailing words of 0 are padding. Runs keep the group small
// (an hour of a marker that is captured, filled now and then, is a few words
// a gap), but a C3D parameter section has at most 255 blocks of 512 bytes and
// a parameter at most 32767 bytes, so a take whose runs do not fit
// kMaxFlagWords is written without the group (the residuals still tell
// filled samples from captured ones).
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace ezc3d {
class c3d;
namespace ParametersNS {
class Parameters;
}
}  // namespace ezc3d

namespace facecap_pcl {
class Take;
namespace io {

/// Words per FLAG_RUNS parameter (255 by 64: 32640 bytes) and in all of them.
constexpr std::size_t kFlagWordsPerParameter = 255 * 64;
constexpr std::size_t kMaxFlagWords = 3 * kFlagWordsPerParameter;

/// The run words of `flags` (#frames by #markers, row-major), or none when a
/// flag has bits beyond the four of SampleFlag or the words pass `max_words`.
std::vector<std::uint16_t> encode_flag_runs(const std::vector<std::uint8_t>& flags, std::size_t frames,
                                            std::size_t markers, std::size_t max_words = kMaxFlagWords);

/// Decodes `words` into `flags`: the first `keep` of the #frames frames by
/// #markers (a file cut short holds fewer frames than its runs describe,
/// and a corrupt FLAG_FRAMES allocates no more than the take). Returns "" or
/// why the words do not describe such a take (flags then unspecified).
std::string decode_flag_runs(const std::vector<std::uint16_t>& words, std::size_t frames, std::size_t markers,
                             std::vector<std::uint8_t>& flags, std::size_t keep = SIZE_MAX);

/// Adds the FACECAP group for `take`'s flags to `c3d`, when they fit.
void add_flag_parameters(const Take& take, ezc3d::c3d& c3d);

/// Sets `take`'s flags from a FACECAP group in `params`, if there is one and
/// it fits the take (its first frames, for a file cut short): flags on the present samples only, and 0 on the missing
/// ones. Otherwise the flags stay as they are, with a warning naming `path`
/// when there was a group.
void restore_flags(Take& take, const ezc3d::ParametersNS::Parameters& params, const std::string& path);

}  // namespace io
}  // namespace facecap_pcl
