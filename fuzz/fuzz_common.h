// SPDX-License-Identifier: MIT
// facecap_pcl fuzzing: what every reader harness shares. The input bytes go
// to a file (the readers take paths, as users call them), the real reader
// reads it, and the outcome must be one of the two documented ones:
//   - a Take that passes check_take (sizes agree, rate finite and positive,
//     units normalized, names unique, samples all-or-nothing, ...) and that
//     survives a CSV and a TRC round trip unchanged; or
//   - facecap_pcl::FormatError whose message names the file.
// Anything else (another exception type, IoError on a readable file, a
// violated invariant, a crash, a sanitizer report) aborts: a finding.
#pragma once

#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <fstream>
#include <set>
#include <string>
#include <typeinfo>

#include "detail/text_encoding.h"
#include "facecap_pcl/errors.h"
#include "facecap_pcl/io/io.h"
#include "facecap_pcl/take.h"

namespace facecap_fuzz {

using facecap_pcl::Take;

[[noreturn]] inline void finding(const std::string& what) {
    std::fprintf(stderr, "\n*** FUZZ FINDING: %s\n", what.c_str());
    std::fflush(stderr);
    std::abort();
}

#define FUZZ_CHECK(cond, what)                                                    \
    do {                                                                          \
        if (!(cond)) ::facecap_fuzz::finding(std::string(what) + " [" #cond "]"); \
    } while (0)

// One file per process, in /dev/shm when there is one (no disk traffic).
inline std::string temp_path(const std::string& stem, const std::string& suffix) {
    const char* dir = access("/dev/shm", W_OK) == 0 ? "/dev/shm" : nullptr;
    if (!dir) dir = std::getenv("TMPDIR");
    if (!dir) dir = "/tmp";
    return std::string(dir) + "/facecap-fuzz-" + std::to_string(getpid()) + "-" + stem + suffix;
}

inline void write_bytes(const std::string& path, const uint8_t* data, size_t size) {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
    out.close();
    if (!out) finding("cannot write the fuzz input to " + path);
}

inline bool same_double(double a, double b) { return (std::isnan(a) && std::isnan(b)) || a == b; }

// The invariants of a Take as a reader returns it.
inline void check_take(const Take& t, bool need_frames) {
    const std::size_t f = t.num_frames(), m = t.num_markers(), u = t.num_unlabeled();
    if (need_frames) FUZZ_CHECK(f > 0, "a text reader returned a take without frames");
    FUZZ_CHECK(std::isfinite(t.rate()) && t.rate() > 0.0, "rate not finite and positive");
    FUZZ_CHECK(t.units() == "mm" || t.units() == "cm" || t.units() == "m", "units not normalized: '" + t.units() + "'");
    FUZZ_CHECK(t.positions().size() == f * m * 3, "positions size != frames*markers*3");
    FUZZ_CHECK(t.flags().size() == f * m, "flags size != frames*markers");
    FUZZ_CHECK(!t.has_residuals() || t.residuals().size() == f * m, "residuals size != frames*markers");
    FUZZ_CHECK(!t.has_camera_masks() || t.camera_masks().size() == f * m, "camera masks size != frames*markers");
    FUZZ_CHECK(std::isfinite(t.residual_scale()) && t.residual_scale() >= 0.0,
               "a negative or non-finite residual scale");
    FUZZ_CHECK(t.unlabeled_samples() <= f * u, "more fragment samples than frames*fragments");
    FUZZ_CHECK(t.unlabeled_names().size() == u, "unlabeled names size");
    FUZZ_CHECK(m + u > 0, "a take without any point");
    std::set<std::string> seen;
    for (const auto& n : t.unlabeled_names())
        FUZZ_CHECK(facecap_pcl::detail::is_valid_utf8(n), "a fragment name that is not UTF-8");
    for (const auto& w : t.warnings()) FUZZ_CHECK(facecap_pcl::detail::is_valid_utf8(w), "a warning that is not UTF-8");
    for (const auto& n : t.names()) {
        FUZZ_CHECK(!n.empty(), "empty marker name");
        FUZZ_CHECK(facecap_pcl::detail::is_valid_utf8(n), "marker name not UTF-8 (Python could not decode it)");
        FUZZ_CHECK(n[0] != '*', "unlabeled name '" + n + "' among the markers");
        FUZZ_CHECK(seen.insert(n).second, "duplicate marker name '" + n + "'");
        FUZZ_CHECK(n.front() != ' ' && n.back() != ' ' && n.front() != '\t' && n.back() != '\t',
                   "marker name '" + n + "' not trimmed");
        FUZZ_CHECK(t.marker_index(n) < m, "marker_index");
    }
    for (std::size_t i = 0; i < f * m; ++i) {
        const double* p = &t.positions()[i * 3];
        const int finite = std::isfinite(p[0]) + std::isfinite(p[1]) + std::isfinite(p[2]);
        const int nan = std::isnan(p[0]) + std::isnan(p[1]) + std::isnan(p[2]);
        FUZZ_CHECK(finite + nan == 3, "an infinite coordinate in a take");
        FUZZ_CHECK(finite == 0 || finite == 3, "a sample with some coordinates missing (frame " +
                                                       std::to_string(i / m) + ", marker '" + t.names()[i % m] + "')");
        const bool present = finite == 3;
        FUZZ_CHECK(present || t.flags()[i] == 0, "a missing sample carries flags");
        if (t.has_residuals() && present)
            FUZZ_CHECK(std::isfinite(t.residuals()[i]) && t.residuals()[i] >= 0.0,
                       "a present sample with a negative or non-finite residual");
        if (t.has_camera_masks())
            FUZZ_CHECK(t.camera_masks()[i] <= 0x7F && (present || t.camera_masks()[i] == 0),
                       "a camera mask past seven cameras, or on a missing sample");
    }
    // Each fragment's span lies in the take and starts and ends with a
    // present sample (the readers trim it).
    for (std::size_t k = 0; k < u; ++k) {
        const Take::Span sp = t.unlabeled_span(k);
        FUZZ_CHECK(sp.end() <= f, "a fragment's span passes the last frame");
        for (std::size_t i = 0; i < sp.length; ++i) {
            const double* p = sp.xyz + 3 * i;
            const int finite = std::isfinite(p[0]) + std::isfinite(p[1]) + std::isfinite(p[2]);
            const int nan = std::isnan(p[0]) + std::isnan(p[1]) + std::isnan(p[2]);
            FUZZ_CHECK(finite + nan == 3, "an infinite unlabeled coordinate");
            FUZZ_CHECK(finite == 0 || finite == 3, "an unlabeled sample with some coordinates missing");
            if (i == 0 || i + 1 == sp.length) FUZZ_CHECK(finite == 3, "a fragment's span is not trimmed");
        }
    }
}

// Writing the take as CSV or TRC (lossless text: shortest round-trip
// numbers) and reading it back must give the same take: catches reads that
// build a take the library itself cannot represent, and writers that lose or
// mangle what a reader accepted. Fragment names are not compared (writers
// name unnamed fragments), flags only for CSV and only when they carry more
// than kCaptured (without flag columns a reader marks present samples
// captured).
inline void check_round_trip(const Take& t, const std::string& format) {
    const std::string path = temp_path("roundtrip", "." + format);
    facecap_pcl::io::WriteOptions wo;
    wo.format = format;
    facecap_pcl::io::ReadOptions ro;
    ro.format = format;
    Take back;
    try {
        facecap_pcl::io::write(t, path, wo);
        back = facecap_pcl::io::read(path, ro);
    } catch (const std::invalid_argument& e) {
        std::remove(path.c_str());
        // A documented refusal to write (a name the format cannot hold).
        return;
    } catch (const std::exception& e) {
        std::remove(path.c_str());
        finding(format + " round trip failed: " + typeid(e).name() + ": " + e.what());
    }
    std::remove(path.c_str());
    const std::string what = format + " round trip: ";
    FUZZ_CHECK(back.num_frames() == t.num_frames(), what + "frames");
    FUZZ_CHECK(back.names() == t.names(), what + "names");
    FUZZ_CHECK(back.rate() == t.rate(), what + "rate");
    FUZZ_CHECK(back.units() == t.units(), what + "units");
    FUZZ_CHECK(back.first_frame() == t.first_frame(), what + "first_frame");
    FUZZ_CHECK(back.num_unlabeled() == t.num_unlabeled(), what + "fragment count");
    for (std::size_t i = 0; i < t.positions().size(); ++i)
        FUZZ_CHECK(same_double(back.positions()[i], t.positions()[i]), what + "positions");
    const std::vector<double> tu = t.unlabeled_dense(), bu = back.unlabeled_dense();
    for (std::size_t i = 0; i < tu.size() && i < bu.size(); ++i)
        FUZZ_CHECK(same_double(bu[i], tu[i]), what + "fragments");
    bool rich_flags = false;
    for (auto fl : t.flags()) rich_flags |= (fl & ~facecap_pcl::kCaptured) != 0;
    if (format == "csv" && rich_flags) FUZZ_CHECK(back.flags() == t.flags(), what + "flags");
}

// Reads `data` as `format` through io::read (with `options`, e.g. the rate
// and units a headerless file needs) and checks the outcome.
inline int run_reader(const uint8_t* data, size_t size, const std::string& format, const std::string& suffix,
                      facecap_pcl::io::ReadOptions options = {}) {
    static const std::string path = temp_path("input", suffix);
    write_bytes(path, data, size);
    options.format = format;
    Take take;
    try {
        take = facecap_pcl::io::read(path, options);
    } catch (const facecap_pcl::FormatError& e) {
        FUZZ_CHECK(std::strstr(e.what(), path.c_str()) != nullptr,
                   std::string("FormatError without the file name: ") + e.what());
        FUZZ_CHECK(facecap_pcl::detail::is_valid_utf8(e.what()),
                   std::string("FormatError message not UTF-8: ") + e.what());
        return 0;
    } catch (const facecap_pcl::IoError& e) {
        finding(std::string("IoError on a readable file: ") + e.what());
    } catch (const std::exception& e) {
        finding(std::string("undocumented exception ") + typeid(e).name() + ": " + e.what());
    } catch (...) {
        finding("a non-std exception escaped the reader");
    }
    check_take(take, format != "c3d");
    FUZZ_CHECK(take.source_path() == path, "source_path is not the file read");
    check_round_trip(take, "csv");
    check_round_trip(take, "trc");
    return 0;
}

}  // namespace facecap_fuzz
