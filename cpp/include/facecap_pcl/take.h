// SPDX-License-Identifier: MIT
// facecap_pcl: the Take, a marker capture of #F frames by #M markers.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace facecap_pcl {

/// Row-major #N by 3 matrix: a NumPy (N, 3) float64 C array maps onto it.
using RowMatrixX3d = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;

/// Per-sample provenance bits stored in Take::flags().
enum SampleFlag : std::uint8_t {
    kCaptured = 1,  ///< the sample came from the capture as a labeled point
    kLabeled = 2,   ///< it came from an unlabeled fragment joined to the marker
    kFilled = 4,    ///< it was estimated by gap filling
    kFiltered = 8,  ///< it was changed by noise removal
};

/// Normalizes a unit name: "mm", "millimeter(s)", "cm", "centimeter(s)",
/// "m", "meter(s)" (case-insensitive, anything after the first word ignored).
/// \throws std::invalid_argument for anything else.
std::string normalize_units(const std::string& units);

/// How many millimetres one unit is: 1 for "mm", 10 for "cm", 1000 for "m".
double millimetres_per_unit(const std::string& units);

/// A capture: #F by #M by 3 positions in one contiguous C-order buffer, a
/// missing sample is NaN (never 0). Unlabeled fragments live beside it, each
/// as its own span of frames.
class Take {
public:
    Take() = default;

    /// A take of `frames` frames with every sample missing.
    /// \throws std::invalid_argument for duplicate or empty marker names, a
    ///         rate that is not positive and finite, or unknown units.
    Take(std::size_t frames, std::vector<std::string> names, double rate, const std::string& units = "mm",
         long first_frame = 0);

    std::size_t num_frames() const { return frames_; }
    std::size_t num_markers() const { return names_.size(); }
    std::size_t num_unlabeled() const { return unlabeled_names_.size(); }

    const std::vector<std::string>& names() const { return names_; }
    double rate() const { return rate_; }
    const std::string& units() const { return units_; }
    long first_frame() const { return first_frame_; }
    double duration_s() const { return frames_ / rate_; }

    void set_rate(double rate);
    void set_units(const std::string& units);  ///< relabels, does not scale
    void set_first_frame(long first_frame) { first_frame_ = first_frame; }
    void rename_marker(std::size_t marker, const std::string& name);

    /// Index of marker `name`. \throws std::invalid_argument naming it.
    std::size_t marker_index(const std::string& name) const;
    bool has_marker(const std::string& name) const;

    // --- labeled positions, #F by #M by 3 -----------------------------------
    double* positions_data() { return positions_.data(); }
    const double* positions_data() const { return positions_.data(); }
    std::vector<double>& positions() { return positions_; }
    const std::vector<double>& positions() const { return positions_; }

    /// One frame as a #M by 3 row-major view of the take's memory.
    Eigen::Map<RowMatrixX3d> frame(std::size_t f);
    Eigen::Map<const RowMatrixX3d> frame(std::size_t f) const;

    Eigen::Map<Eigen::Vector3d> at(std::size_t f, std::size_t m) {
        return Eigen::Map<Eigen::Vector3d>(&positions_[(f * num_markers() + m) * 3]);
    }
    Eigen::Map<const Eigen::Vector3d> at(std::size_t f, std::size_t m) const {
        return Eigen::Map<const Eigen::Vector3d>(&positions_[(f * num_markers() + m) * 3]);
    }
    /// True when the sample has three finite coordinates.
    bool present(std::size_t f, std::size_t m) const {
        const double* p = &positions_[(f * num_markers() + m) * 3];
        return std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]);
    }
    std::size_t count_present() const;

    // --- per-sample provenance, #F by #M SampleFlag bits ----------------------
    std::vector<std::uint8_t>& flags() { return flags_; }
    const std::vector<std::uint8_t>& flags() const { return flags_; }
    std::uint8_t flag(std::size_t f, std::size_t m) const { return flags_[f * num_markers() + m]; }
    /// Sets kCaptured on every present sample that has no flag yet.
    void mark_present_as_captured();

    // --- optional residuals, #F by #M (empty when the source had none) -------
    // In take units, -1 at gaps. A C3D stores a residual as a byte times
    // |POINT:SCALE|: residual_scale() is that step (0 when unknown), so that
    // a writer can give each residual back its byte.
    std::vector<double>& residuals() { return residuals_; }
    const std::vector<double>& residuals() const { return residuals_; }
    bool has_residuals() const { return !residuals_.empty(); }
    double residual_scale() const { return residual_scale_; }
    /// \throws std::invalid_argument unless `scale` is 0 or positive and finite.
    void set_residual_scale(double scale);

    // --- optional camera masks, #F by #M (empty when the source had none) ----
    // Bit k set: camera k + 1 saw the sample (C3D keeps seven cameras); 0 at
    // gaps and where the source recorded no camera.
    std::vector<std::uint8_t>& camera_masks() { return camera_masks_; }
    const std::vector<std::uint8_t>& camera_masks() const { return camera_masks_; }
    bool has_camera_masks() const { return !camera_masks_.empty(); }

    // --- unlabeled fragments ---------------------------------------------------
    // Each fragment (unlabeled column) keeps only its span: the frames from its
    // first to its last present sample, #length by 3 (NaN allowed inside).
    // A take with thousands of short fragments costs what they hold, not
    // #F by #U by 3.
    const std::vector<std::string>& unlabeled_names() const { return unlabeled_names_; }
    /// Appends one empty fragment and returns its index.
    std::size_t add_unlabeled(const std::string& name);
    /// Appends fragment `name` with the samples of frames [first, first +
    /// xyz.size() / 3) and returns its index; the span is trimmed to its
    /// present samples.
    /// \throws std::invalid_argument when xyz is not #length by 3 or the span
    ///         passes the last frame, or for a duplicate name.
    std::size_t add_unlabeled(const std::string& name, std::size_t first, std::vector<double> xyz);
    /// Replaces all fragments from a dense #F by #U by 3 array (NaN missing).
    void set_unlabeled(const std::vector<double>& data, std::vector<std::string> names);
    /// The fragments as one dense #F by #U by 3 array (NaN outside each span).
    std::vector<double> unlabeled_dense() const;

    /// Fragment u's span: its first frame, its length and its #length by 3
    /// samples (length 0 for an empty fragment).
    struct Span {
        std::size_t first = 0;
        std::size_t length = 0;
        const double* xyz = nullptr;
        std::size_t end() const { return first + length; }
        bool contains(std::size_t f) const { return f >= first && f < first + length; }
    };
    Span unlabeled_span(std::size_t u) const;
    /// Fragment u at frame f (NaN outside its span).
    Eigen::Vector3d unlabeled_at(std::size_t f, std::size_t u) const;
    bool unlabeled_present(std::size_t f, std::size_t u) const;
    /// Sets fragment u at frame f, growing its span to hold f.
    void set_unlabeled_at(std::size_t f, std::size_t u, const Eigen::Vector3d& xyz);
    /// How many fragment samples the take holds (over all spans).
    std::size_t unlabeled_samples() const;

    /// A copy without the unlabeled fragments.
    Take without_unlabeled() const;

    /// Frames [first, last) as a new take (Python's take[first:last]): the
    /// rate, units, flags, residuals, camera masks, source and warnings are kept,
    /// first_frame() grows by `first`, and each unlabeled fragment is cut to
    /// the range (one with no sample in it is left out).
    /// \throws std::out_of_range unless first <= last <= num_frames().
    Take slice_frames(std::size_t first, std::size_t last) const;

    /// The markers `names`, in that order, as a new take; everything else
    /// (fragments included) is kept.
    /// \throws std::invalid_argument naming an unknown or repeated marker.
    Take select_markers(const std::vector<std::string>& names) const;

    /// A copy with positions (and unlabeled points), residuals and the
    /// residual scale in `units`.
    Take to_units(const std::string& units) const;

    /// The file this take was read from ("" when built in memory). Writers
    /// refuse to write onto it.
    const std::string& source_path() const { return source_path_; }
    void set_source_path(std::string path) { source_path_ = std::move(path); }

    /// What a reader (or a stage) found unusual and worked around, one line
    /// each, e.g. a duplicated label that was renamed. Copies keep them.
    const std::vector<std::string>& warnings() const { return warnings_; }
    /// Adds a warning, made UTF-8 (the bytes of a file it quotes read as
    /// Windows-1252 where they are not), as every name of a take is.
    void add_warning(const std::string& warning);

private:
    /// A take with this one's rate, units, residual scale, source and warnings, `frames`
    /// frames of `names` from `first_frame`, and no buffers yet.
    Take with_metadata(std::size_t frames, std::vector<std::string> names, long first_frame) const;

    std::size_t frames_ = 0;
    std::vector<std::string> names_;
    double rate_ = 0.0;
    std::string units_ = "mm";
    long first_frame_ = 0;
    std::vector<double> positions_;
    std::vector<std::uint8_t> flags_;
    std::vector<double> residuals_;
    double residual_scale_ = 0.0;
    std::vector<std::uint8_t> camera_masks_;
    struct Fragment {
        std::size_t first = 0;
        std::vector<double> xyz;  // #length by 3
    };
    std::vector<std::string> unlabeled_names_;
    std::vector<Fragment> unlabeled_;
    std::string source_path_;
    std::vector<std::string> warnings_;
};

/// The largest coordinate magnitude a take may hold, in millimetres (1000 km).
/// A larger value is a corrupt sample, not a position: its squares lose the
/// precision (or overflow) that local frames and filters need, and the float
/// point clouds of the k-d trees cannot hold it.
constexpr double kMaxCoordinateMm = 1e9;

/// Checks every present sample (labeled and unlabeled) against
/// kMaxCoordinateMm in the take's units. `what` (e.g. "clean") starts the
/// message.
/// \throws std::invalid_argument naming the marker or fragment, the frame and
///         the value of the first sample out of range.
void check_coordinates(const Take& take, const std::string& what);

/// The same check on one frame of `count` points (#count by 3, NaN missing)
/// named `names` (may be empty: points are then numbered), for streaming input.
void check_coordinates(const double* xyz, std::size_t count, const std::string& units,
                       const std::vector<std::string>& names, const std::string& what);

/// One run of consecutive missing frames of one marker, [first, first+length).
struct Gap {
    std::size_t marker = 0;
    std::size_t first = 0;
    std::size_t length = 0;
    bool interior = false;  ///< valid samples on both sides
};

/// Every gap of every marker, in marker then frame order.
std::vector<Gap> find_gaps(const Take& take);

/// The gaps of one marker (or of one unlabeled column's present span).
std::vector<Gap> find_gaps(const Take& take, std::size_t marker);

}  // namespace facecap_pcl
