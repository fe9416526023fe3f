// SPDX-License-Identifier: MIT
// facecap_pcl tests: shared helpers.
#pragma once

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include <Eigen/Geometry>

#include "facecap_pcl/io/io.h"
#include "facecap_pcl/take.h"

// In a test body: skips the test when `path` (a file or folder of
// ../shared, which a clone without it lacks) does not exist, and fails it in
// CI, which always has it.
#define FACECAP_REQUIRE_SHARED(path)                                      \
    do {                                                                  \
        if (!std::filesystem::exists(path)) {                             \
            if (std::getenv("CI")) FAIL() << "CI run without " << (path); \
            GTEST_SKIP() << (path) << " not present";                     \
        }                                                                 \
    } while (0)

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
            t.at(f, m) = Eigen::Vector3d(10.0 * m + std::sin(0.1 * f), 3.25 * m - 0.5 * f, 100.0 + 0.01 * f * m);
    for (std::size_t f = 10; f < 15; ++f) t.at(f, 1).setConstant(std::nan(""));
    for (std::size_t f = 0; f < 3; ++f) t.at(f, 3).setConstant(std::nan(""));
    t.mark_present_as_captured();
    const std::size_t u = t.add_unlabeled("*1");
    for (std::size_t f = 10; f < 15; ++f) t.set_unlabeled_at(f, u, Eigen::Vector3d(10.5, 3.0 - 0.5 * f, 100.0));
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
        if (std::isfinite(a.positions()[i])) d = std::max(d, std::abs(a.positions()[i] - b.positions()[i]));
    return d;
}

}  // namespace testing
}  // namespace facecap_pcl

namespace facecap_pcl {
namespace testing {

/// A synthetic "face": a 6 x 5 grid of markers on a spherical cap (radius
/// 120 mm, spacing ~25 mm), moving rigidly with a smooth rotation and
/// translation; `bend` adds a non-rigid sinusoidal bulge of that amplitude.
inline Take make_face_take(std::size_t frames = 120, double bend = 0.0) {
    std::vector<std::string> names;
    RowMatrixX3d ref(30, 3);
    for (int r = 0; r < 5; ++r)
        for (int c = 0; c < 6; ++c) {
            const double x = (c - 2.5) * 25.0 + (r % 2) * 7.0, y = (r - 2.0) * 25.0;
            const double z = std::sqrt(120.0 * 120.0 - x * x - y * y) - 120.0;
            ref.row(r * 6 + c) << x, y, z;
            names.push_back("M" + std::to_string(r) + std::to_string(c));
        }
    Take t(frames, names, 120.0, "mm");
    for (std::size_t f = 0; f < frames; ++f) {
        const double s = static_cast<double>(f) / 120.0;
        const Eigen::Matrix3d rot = (Eigen::AngleAxisd(0.6 * std::sin(2.1 * s), Eigen::Vector3d::UnitY()) *
                                     Eigen::AngleAxisd(0.3 * std::sin(1.3 * s + 0.4), Eigen::Vector3d::UnitX()) *
                                     Eigen::AngleAxisd(0.2 * std::cos(0.7 * s), Eigen::Vector3d::UnitZ()))
                                            .toRotationMatrix();
        const Eigen::Vector3d shift(40.0 * std::sin(s), 15.0 * s, 1000.0 + 10.0 * std::cos(3.0 * s));
        for (int m = 0; m < 30; ++m) {
            Eigen::Vector3d p = ref.row(m).transpose();
            if (bend != 0.0 && f > 0) p.z() += bend * std::sin(4.0 * s) * std::cos(p.x() / 40.0);
            t.at(f, m) = rot * p + shift;
        }
    }
    t.mark_present_as_captured();
    return t;
}

/// One of the four AnimFace takes shipped in data/animface/ ("Jaw",
/// "Cheeks", "Eyebrows", "Nose"), in mm.
inline Take animface_mm(const std::string& name) {
    return io::read(std::string(FACECAP_DATA_DIR) + "/animface/" + name + "MoCap.csv").to_units("mm");
}

/// n points drawn uniformly from the cube [-scale, scale]^3.
inline RowMatrixX3d random_points(int n, std::mt19937& gen, double scale = 30.0) {
    std::uniform_real_distribution<double> u(-scale, scale);
    RowMatrixX3d p(n, 3);
    for (Eigen::Index i = 0; i < p.size(); ++i) p.data()[i] = u(gen);
    return p;
}

/// `t` with Gaussian noise of `sd` (1 mm by default) on every coordinate, from `gen`.
inline Take with_noise(const Take& t, std::mt19937& gen, double sd = 1.0) {
    std::normal_distribution<double> noise(0.0, sd);
    Take out = t;
    for (double& v : out.positions()) v += noise(gen);
    return out;
}

/// The same from a generator seeded with `seed`.
inline Take with_noise(const Take& t, unsigned seed) {
    std::mt19937 gen(seed);
    return with_noise(t, gen);
}

/// Marker m of `t` missing over frames [first, until], and back as the
/// unlabeled fragment `name` after `last` (first <= last <= until).
inline void fragment_after_gap(Take& t, std::size_t m, std::size_t first, std::size_t last, std::size_t until,
                               const std::string& name) {
    const std::size_t u = t.add_unlabeled(name);
    for (std::size_t f = first; f <= until; ++f) {
        if (f > last) t.set_unlabeled_at(f, u, t.at(f, m));
        t.at(f, m).setConstant(std::nan(""));
        t.flags()[f * t.num_markers() + m] = 0;
    }
}

}  // namespace testing
}  // namespace facecap_pcl
