// SPDX-License-Identifier: MIT
// facecap_pcl (private): assembles a Take from point columns as the readers
// see them, splitting unlabeled points ("*12" or empty labels) from markers.
#pragma once

#include <string>
#include <vector>

#include "facecap_pcl/take.h"

namespace facecap_pcl {
namespace detail {

/// Gathers unlabeled columns frame by frame (frames in increasing order) into
/// their spans, so that a reader never holds #F by #U by 3: a column keeps
/// the samples from its first to its last present one.
class FragmentCollector {
public:
    explicit FragmentCollector(std::size_t columns) : cols_(columns) {}
    /// Column j at frame f (NaN where missing).
    void add(std::size_t f, std::size_t j, const double* xyz);
    /// Appends the columns to `take` as its fragments, named `names`.
    void finish(Take& take, const std::vector<std::string>& names);

private:
    struct Column {
        std::size_t first = 0;    // its first present sample (when xyz is not empty)
        std::vector<double> xyz;  // from there to its last present sample, by 3
    };
    std::vector<Column> cols_;
};

class TakeBuilder {
public:
    /// \throws FormatError naming `path` when two labeled points share a name.
    TakeBuilder(std::vector<std::string> point_names, std::string path);

    std::size_t num_points() const { return names_.size(); }
    /// Appends one frame's #P by 3 values (NaN where missing).
    void add_frame(const double* xyz);
    /// Appends one frame's per-point flags (optional; all or no frames).
    void add_flags(const std::uint8_t* flags);
    void add_residuals(const double* residuals);
    void add_camera_masks(const std::uint8_t* masks);
    void reserve(std::size_t frames);
    std::size_t num_frames() const;

    /// \throws FormatError for a bad rate or units, naming `path`.
    Take build(double rate, const std::string& units, long first_frame);

private:
    std::vector<std::string> names_;
    std::string path_;
    std::vector<double> data_;
    std::vector<std::uint8_t> flags_;
    std::vector<double> residuals_;
    std::vector<std::uint8_t> camera_masks_;
};

}  // namespace detail
}  // namespace facecap_pcl
