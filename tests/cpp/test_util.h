// SPDX-License-Identifier: MIT
// facecap_pcl tests: shared helpers.
#pragma once

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include "facecap_pcl/take.h"

namespace facecap_pcl {
namespace testing {

/// A fresh, empty folder under the system temp dir, removed at destruction.
class TempDir {
public:
    TempDir() {
        std::random_device rd;
        path_ = std::filesystem::temp_directory_path() /
                ("facecap_test_" + std::to_string(rd()) + std::to_string(rd()));
        std::filesystem::create_directories(path_);
    }
    ~TempDir() {
        std::error_code ec;
        std::filesystem::remove_all(path_, ec);
    }
    std::string file(const std::string& name) const { return (path_ / name).string(); }

private:
    std::filesystem::path path_;
};

inline void write_text(const std::string& path, const std::string& text) {
    std::ofstream out(path, std::ios::binary);
    out << text;
}

/// A small take with smooth motion, a few gaps and one unlabeled fragment.
inline Take make_gappy_take(std::size_t frames = 50) {
    Take t(frames, {"A", "B", "C", "D"}, 120.0, "mm", 7);
    for (std::size_t f = 0; f < frames; ++f)
        for (std::size_t m = 0; m < 4; ++m)
            t.at(f, m) = Eigen::Vector3d(10.0 * m + std::sin(0.1 * f), 3.25 * m - 0.5 * f,
                                         100.0 + 0.01 * f * m);
    for (std::size_t f = 10; f < 15; ++f) t.at(f, 1).setConstant(std::nan(""));
    for (std::size_t f = 0; f < 3; ++f) t.at(f, 3).setConstant(std::nan(""));
    t.mark_present_as_captured();
    const std::size_t u = t.add_unlabeled("*1");
    for (std::size_t f = 10; f < 15; ++f)
        t.unlabeled_at(f, u) = Eigen::Vector3d(10.5, 3.0 - 0.5 * f, 100.0);
    return t;
}

inline bool same_missing(const Take& a, const Take& b) {
    if (a.num_frames() != b.num_frames() || a.num_markers() != b.num_markers()) return false;
    for (std::size_t f = 0; f < a.num_frames(); ++f)
        for (std::size_t m = 0; m < a.num_markers(); ++m)
            if (a.present(f, m) != b.present(f, m)) return false;
    return true;
}

inline double max_abs_diff(const Take& a, const Take& b) {
    double d = 0.0;
    for (std::size_t i = 0; i < a.positions().size(); ++i)
        if (std::isfinite(a.positions()[i]))
            d = std::max(d, std::abs(a.positions()[i] - b.positions()[i]));
    return d;
}

}  // namespace testing
}  // namespace facecap_pcl
