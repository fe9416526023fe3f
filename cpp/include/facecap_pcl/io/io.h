// SPDX-License-Identifier: MIT
// facecap_pcl: reading and writing takes (C3D, TRC, CSV, Vicon Nexus CSV;
// OptiTrack Motive CSV and Qualisys QTM TSV exports read only).
#pragma once

#include <string>
#include <vector>

#include "facecap_pcl/errors.h"
#include "facecap_pcl/take.h"

namespace facecap_pcl {
namespace io {

/// Options for io::read.
struct ReadOptions {
    /// "c3d", "trc", "csv" (ours, or a headerless numeric CSV), "vicon_csv",
    /// "optitrack_csv" (Motive), "qtm_tsv" (Qualisys); empty: from the suffix
    /// and, for .csv, from the first line.
    std::string format;
    /// Overrides the file's frame rate when > 0.
    double rate = 0.0;
    /// Overrides the file's units when not empty ("mm", "cm", "m").
    std::string units;
    /// The marker names of a headerless CSV's columns, in order; empty:
    /// M1..Mn. Files that name their markers refuse it.
    std::vector<std::string> names;
    /// C3D: also keep the points that are model outputs, not markers (the
    /// angles, forces, moments and powers of Vicon's models, which
    /// POINT:ANGLES, FORCES, MOMENTS and POWERS list), as markers under
    /// their labels. Left out by default; the take's warnings say how many.
    bool computed_points = false;
};

/// A ReadOptions field, as error hints name it.
enum class ReadOption { kFormat, kRate, kUnits, kNames };

/// "format", "rate", "units", "names": the field's name in C++ and Python.
const char* read_option_name(ReadOption option);

/// A FormatError that one or more read options would cure: the file lacks
/// what `options` supply (advice kPass: no frame rate, no units, no header),
/// or it conflicts with one given (kDrop: names= for a file that names its
/// markers); `optional` ones may help too (names= for a headerless file).
/// what() is problem() followed by the advice in C++ / Python spelling
/// ("; pass rate=<Hz>, units=..."); a command line reads problem(),
/// options(), optional() and advice() and names its own flags instead.
class ReadOptionError : public FormatError {
public:
    enum class Advice { kPass, kDrop };
    ReadOptionError(std::string problem, std::vector<ReadOption> options, Advice advice = Advice::kPass,
                    std::vector<ReadOption> optional = {});
    const std::string& problem() const { return problem_; }
    const std::vector<ReadOption>& options() const { return options_; }
    const std::vector<ReadOption>& optional() const { return optional_; }
    Advice advice() const { return advice_; }

private:
    std::string problem_;
    std::vector<ReadOption> options_;
    std::vector<ReadOption> optional_;
    Advice advice_;
};

/// Options for io::write.
struct WriteOptions {
    std::string format;  ///< empty: from the suffix
};

/// Detects the format of `path` ("c3d", "trc", "csv", "vicon_csv",
/// "optitrack_csv", "qtm_tsv"): .c3d, .trc, .tsv (QTM), and for .csv the
/// first line ("Trajectories": Vicon; "Format Version,...": Motive).
/// \throws FormatError (a ReadOptionError) when the suffix names no format.
std::string detect_format(const std::string& path);

/// Reads a take. \throws IoError when the file cannot be read, FormatError
/// when it is truncated, malformed or inconsistent; messages name the file.
Take read(const std::string& path, const ReadOptions& options = {});

/// Writes a take atomically (a temporary file beside it, then rename).
/// \throws IoError when `path` is the file `take` was read from, or on any
/// file-system error; the old file at `path` is left intact then.
void write(const Take& take, const std::string& path, const WriteOptions& options = {});

// Per-format entry points (same contracts as read / write).
/// What the C3D reader reads past (a renamed duplicate label, labels beyond
/// POINT:USED, a last frame cut short, analog parameters that do not fit,
/// truncated units) is listed in the take's warnings().
Take read_c3d(const std::string& path, bool computed_points = false);
void write_c3d(const Take& take, const std::string& path);
Take read_trc(const std::string& path);
void write_trc(const Take& take, const std::string& path);
/// `rate_override` (> 0) and `units_override` (not empty) replace or supply
/// what the file's metadata says. A file whose first line is numbers has no
/// header: each row is a frame of x,y,z per marker (or frame,time and then
/// those), named `names` or M1..Mn; the rate and units must be given.
Take read_csv(const std::string& path, double rate_override = 0.0, const std::string& units_override = "",
              const std::vector<std::string>& names = {});
void write_csv(const Take& take, const std::string& path);
Take read_vicon_csv(const std::string& path);
/// OptiTrack Motive CSV export (format versions 1.1x to 1.2x): marker
/// columns become markers ("Unlabeled ..." ones fragments); rigid-body,
/// bone and marker-constraint columns are skipped, with a take warning.
/// `options.rate` / `options.units` supply a rate or units the header lacks.
Take read_optitrack_csv(const std::string& path, const ReadOptions& options = {});
/// Qualisys QTM TSV export of 3D data, with or without its column-header
/// row and its Frame / Time columns.
Take read_qtm_tsv(const std::string& path, const ReadOptions& options = {});

}  // namespace io
}  // namespace facecap_pcl
