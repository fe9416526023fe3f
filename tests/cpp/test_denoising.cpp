// SPDX-License-Identifier: MIT
// facecap_pcl tests: denoising.
#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <limits>
#include <random>

#include "facecap_pcl/denoising.h"
#include "facecap_pcl/io/io.h"
#include "facecap_pcl/local_coords.h"
#include "facecap_pcl/pipeline.h"
#include "facecap_pcl/rigid_fit.h"
#include "test_util.h"

namespace facecap_pcl {
namespace {

double edge_rms(const Take& a, const Take& truth, const MarkerMesh& mesh) {
    double s = 0.0;
    std::size_t n = 0;
    for (std::size_t f = 0; f < a.num_frames(); ++f)
        for (const auto& [i, j] : mesh.edges()) {
            const double la = (a.at(f, i) - a.at(f, j)).norm(), lt = (truth.at(f, i) - truth.at(f, j)).norm();
            s += (la - lt) * (la - lt);
            ++n;
        }
    return std::sqrt(s / static_cast<double>(n));
}

double rms(const Take& a, const Take& truth) {
    double s = 0.0;
    std::size_t n = 0;
    for (std::size_t f = 0; f < a.num_frames(); ++f)
        for (std::size_t m = 0; m < a.num_markers(); ++m)
            if (a.present(f, m)) s += (a.at(f, m) - truth.at(f, m)).squaredNorm(), ++n;
    return std::sqrt(s / static_cast<double>(n));
}

// How many samples of `a` lie farther than `distance` from those of `b`.
std::size_t samples_moved_more_than(const Take& a, const Take& b, double distance) {
    std::size_t n = 0;
    for (std::size_t f = 0; f < a.num_frames(); ++f)
        for (std::size_t m = 0; m < a.num_markers(); ++m) n += (a.at(f, m) - b.at(f, m)).norm() > distance;
    return n;
}

class Kernels : public ::testing::TestWithParam<const char*> {};

TEST_P(Kernels, RigidMotionKeepsTheShape) {
    const Take t = testing::make_face_take(240);
    const MarkerMesh mesh = MarkerMesh::from_take(t);
    DenoiseOptions o;
    o.kernel = GetParam();
    const DenoiseResult r = denoise(t, &mesh, o);
    EXPECT_LT(testing::max_abs_diff(r.take, t), 1e-6) << GetParam();
    EXPECT_LT(edge_rms(r.take, t, mesh), 1e-7);
    EXPECT_EQ(r.report.spikes_removed, 0u);
    EXPECT_EQ(r.report.filtered, 240u * 30u);
}

INSTANTIATE_TEST_SUITE_P(All, Kernels, ::testing::Values("butterworth", "mean", "gaussian", "savgol"));

TEST(Denoising, GlobalButterworthBreaksTheShapeUnderRotationButLocalDoesNot) {
    const Take t = testing::make_face_take(480);
    const MarkerMesh mesh = MarkerMesh::from_take(t);
    DenoiseOptions local, global;
    global.kernel = "butterworth_global";
    local.cutoff_hz = global.cutoff_hz = 1.0;
    const double e_local = edge_rms(denoise(t, &mesh, local).take, t, mesh);
    const double e_global = edge_rms(denoise(t, &mesh, global).take, t, mesh);
    EXPECT_LT(e_local, 1e-6);
    EXPECT_GT(e_global, 1e-3);
}

TEST(Denoising, RemovesNoiseAndSpikes) {
    const Take truth = testing::make_face_take(600, 3.0);
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    Take noisy = testing::with_noise(truth, 5);
    const std::size_t spike_f = 300, spike_m = 14;
    noisy.at(spike_f, spike_m) += Eigen::Vector3d(12.0, 0.0, 0.0);
    const DenoiseResult r = denoise(noisy, &mesh, {});
    // This face turns faster than the real takes; docs/cleaning.md has the real-data bar.
    EXPECT_LT(rms(r.take, truth), 0.7 * rms(noisy, truth));
    EXPECT_GE(r.report.iterations, 2);
    bool found = false;
    for (const Spike& s : r.report.spikes) found |= s.frame == spike_f && s.marker == "M22" && s.refilled;
    EXPECT_TRUE(found);
    EXPECT_LT((r.take.at(spike_f, spike_m) - truth.at(spike_f, spike_m)).norm(), 3.0);
    EXPECT_EQ(r.take.flag(spike_f, spike_m), kFilled | kFiltered);
    EXPECT_EQ(r.take.flag(10, 3), kCaptured | kFiltered);
}

// Per marker: the largest |after - before| over the samples captured in
// `before` and present in `after`, and its frame.
std::pair<std::vector<double>, std::vector<std::size_t>> largest_changes(const Take& before, const Take& after) {
    std::vector<double> size(before.num_markers(), 0.0);
    std::vector<std::size_t> frame(before.num_markers(), 0);
    for (std::size_t m = 0; m < before.num_markers(); ++m)
        for (std::size_t f = 0; f < before.num_frames(); ++f) {
            if (!before.present(f, m) || !after.present(f, m)) continue;
            const double d = (after.at(f, m) - before.at(f, m)).norm();
            if (d > size[m]) size[m] = d, frame[m] = f;
        }
    return {size, frame};
}

TEST(Denoising, ReportsEachMarkersLargestCorrection) {
    const Take truth = testing::make_face_take(600, 3.0);
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    Take noisy = testing::with_noise(truth, 5);
    noisy.at(300, 14) += Eigen::Vector3d(12.0, 0.0, 0.0);  // a spike, repaired
    for (const char* kernel : {"butterworth", "butterworth_global", "savgol"}) {
        DenoiseOptions o;
        o.kernel = kernel;
        const DenoiseResult r = denoise(noisy, &mesh, o);
        EXPECT_EQ(r.report.units, "mm");
        const auto [size, frame] = largest_changes(noisy, r.take);
        ASSERT_EQ(r.report.largest_correction.size(), noisy.num_markers()) << kernel;
        ASSERT_EQ(r.report.largest_correction_frame.size(), noisy.num_markers()) << kernel;
        for (std::size_t m = 0; m < noisy.num_markers(); ++m) {
            EXPECT_NEAR(r.report.largest_correction[m], size[m], 1e-9) << kernel << " " << m;
            EXPECT_EQ(r.report.largest_correction_frame[m], frame[m]) << kernel << " " << m;
            EXPECT_GT(size[m], 0.0) << kernel << " " << m;
        }
    }
    const DenoiseResult r = denoise(noisy, &mesh, {});
    EXPECT_EQ(r.report.largest_correction_frame[14], 300u);  // the spike's repair is its largest
    EXPECT_GT(r.report.largest_correction[14], 9.0);
}

// A spike while its marker moves fast against its neighbours (d changes level
// across it) still comes back to the line through d on either side; a spike
// at the take's first frame jumps beyond the limit in d and in the marker's
// own trajectory from the one side there is. Both are taken out.
TEST(Denoising, SpikesDuringFastLocalMotionAndAtTheFirstFrameAreRemoved) {
    const Take truth = [] {
        Take t = testing::make_face_take(240, 2.0);
        // Marker 8 rises 10 mm against its neighbours over frames 98..104 and stays there.
        for (std::size_t f = 98; f < t.num_frames(); ++f) {
            const double s = std::min(1.0, static_cast<double>(f - 98) / 6.0);
            t.at(f, 8).z() += 10.0 * s * s * (3.0 - 2.0 * s);
        }
        return t;
    }();
    Take noisy = testing::with_noise(truth, 11);
    noisy.at(101, 8) += Eigen::Vector3d(0.0, 12.0, 0.0);
    noisy.at(0, 3) += Eigen::Vector3d(12.0, 0.0, 0.0);
    const DenoiseResult r = denoise(noisy, nullptr);
    bool during_motion = false, at_first_frame = false;
    for (const Spike& s : r.report.spikes) {
        during_motion |= s.marker == "M12" && s.frame == 101 && s.refilled;
        at_first_frame |= s.marker == "M03" && s.frame == 0 && s.refilled;
    }
    EXPECT_TRUE(during_motion);
    EXPECT_TRUE(at_first_frame);
    EXPECT_LT((r.take.at(101, 8) - truth.at(101, 8)).norm(), 3.0);
    EXPECT_LT((r.take.at(0, 3) - truth.at(0, 3)).norm(), 3.0);
}

TEST(Denoising, FramesWithOrWithoutTheMarkerJudgeTheSameSpikes) {
    // target_in_frames changes only the smoothing rounds' fits: spikes are
    // judged with fits that leave the marker out either way, and both
    // remove the noise.
    const Take truth = testing::make_face_take(400, 3.0);
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    Take noisy = testing::with_noise(truth, 9);
    for (std::size_t f = 50; f < 400; f += 70) noisy.at(f, f % 30) += Eigen::Vector3d(0.0, 11.0, 4.0);
    DenoiseOptions with, without;
    without.target_in_frames = false;
    const DenoiseResult a = denoise(noisy, &mesh, with), b = denoise(noisy, &mesh, without);
    ASSERT_EQ(a.report.spikes.size(), b.report.spikes.size());
    EXPECT_GE(a.report.spikes.size(), 5u);
    for (std::size_t k = 0; k < a.report.spikes.size(); ++k) {
        EXPECT_EQ(a.report.spikes[k].marker, b.report.spikes[k].marker);
        EXPECT_EQ(a.report.spikes[k].frame, b.report.spikes[k].frame);
        EXPECT_DOUBLE_EQ(a.report.spikes[k].size, b.report.spikes[k].size);
    }
    EXPECT_LT(rms(a.take, truth), 0.7 * rms(noisy, truth));
    EXPECT_LT(rms(b.take, truth), 0.7 * rms(noisy, truth));
    // The rounds differ: the two results are not the same take.
    EXPECT_GT(testing::max_abs_diff(a.take, b.take), 1e-6);
}

TEST(Denoising, TheResultDoesNotDependOnTheThreadCount) {
    const Take truth = testing::make_face_take(600, 3.0);
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    Take noisy = testing::with_noise(truth, 11);
    for (std::size_t f = 100; f < 600; f += 37) noisy.at(f, f % noisy.num_markers()) += Eigen::Vector3d(0.0, 15.0, 0.0);
    for (std::size_t f = 200; f < 260; ++f) noisy.at(f, 5).setConstant(std::nan(""));
    DenoiseOptions one, four;
    one.threads = 1;
    four.threads = 4;
    const DenoiseResult a = denoise(noisy, &mesh, one), b = denoise(noisy, &mesh, four);
    std::size_t differ = 0;
    for (std::size_t k = 0; k < a.take.positions().size(); ++k) {
        const double x = a.take.positions()[k], y = b.take.positions()[k];
        differ += !(x == y || (std::isnan(x) && std::isnan(y)));
    }
    EXPECT_EQ(differ, 0u);
    EXPECT_EQ(a.take.flags(), b.take.flags());
    EXPECT_EQ(a.report.iterations, b.report.iterations);
    ASSERT_EQ(a.report.spikes.size(), b.report.spikes.size());
    EXPECT_GT(a.report.spikes.size(), 5u);
    for (std::size_t k = 0; k < a.report.spikes.size(); ++k) {
        EXPECT_EQ(a.report.spikes[k].marker, b.report.spikes[k].marker);
        EXPECT_EQ(a.report.spikes[k].frame, b.report.spikes[k].frame);
    }
}

// The head's rotation at frame f, as the denoiser fits it: every present
// marker onto the mesh's reference.
bool head_rotation(const Take& take, const MarkerMesh& mesh, std::size_t f, Eigen::Matrix3d* rotation) {
    std::vector<int> ids;
    for (std::size_t m = 0; m < take.num_markers(); ++m)
        if (take.present(f, m)) ids.push_back(static_cast<int>(m));
    RowMatrixX3d src(ids.size(), 3), dst(ids.size(), 3);
    for (std::size_t q = 0; q < ids.size(); ++q) {
        src.row(static_cast<Eigen::Index>(q)) = mesh.reference().row(ids[q]);
        dst.row(static_cast<Eigen::Index>(q)) = take.at(f, static_cast<std::size_t>(ids[q])).transpose();
    }
    Eigen::Vector3d t;
    return fit_rigid(src, dst, rotation, &t);
}

TEST(Denoising, OneRoundFollowsItsDefinition) {
    // One round without the spike test, written out from the public pieces:
    // the head's rotation per frame, p^ from the neighbors (the target in
    // their frames), d = p - p^ in the head's axes, filtfilt per axis and
    // run, and p^ + S(d) back in global axes. Gaps of 20 frames and runs of
    // one and two samples break the series into runs.
    const Take truth = testing::make_face_take(500, 3.0);
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    Take noisy = testing::with_noise(truth, 21);
    for (std::size_t f = 100; f < 130; ++f)
        if (f != 110 && f != 120 && f != 121) noisy.at(f, 7).setConstant(std::nan(""));
    for (std::size_t f = 0; f < 20; ++f) noisy.at(f, 3).setConstant(std::nan(""));
    for (std::size_t f = 480; f < 500; ++f) noisy.at(f, 22).setConstant(std::nan(""));
    DenoiseOptions o;
    o.iterations = 1;
    o.reject_spikes = false;
    o.max_correction = std::numeric_limits<double>::infinity();  // the filter as defined, unbounded
    const DenoiseResult r = denoise(noisy, &mesh, o);
    ASSERT_EQ(r.report.iterations, 1);
    const std::size_t nf = noisy.num_frames(), nm = noisy.num_markers();
    ASSERT_EQ(mesh.names(), noisy.names());
    const LocalPredictor pred(mesh, FrameMethod::kFit, NeighborWeighting::kUniform);
    std::vector<Eigen::Matrix3d> head(nf);
    std::vector<double> ph(nf * nm * 3);
    for (std::size_t f = 0; f < nf; ++f) {
        ASSERT_TRUE(head_rotation(noisy, mesh, f, &head[f]));
        std::vector<int> counts(nm);
        pred.predict_all(noisy.positions_data() + f * nm * 3, ph.data() + f * nm * 3, counts.data(), nullptr, true);
        for (std::size_t m = 0; m < nm; ++m)
            if (counts[m] < o.min_neighbors) ph[(f * nm + m) * 3] = std::nan("");
    }
    std::size_t compared = 0;
    for (std::size_t m = 0; m < nm; ++m) {
        std::vector<std::vector<double>> d(3, std::vector<double>(nf, std::nan("")));
        for (std::size_t f = 0; f < nf; ++f) {
            if (!noisy.present(f, m) || !std::isfinite(ph[(f * nm + m) * 3])) continue;
            const Eigen::Vector3d dl =
                    head[f].transpose() * (noisy.at(f, m) - Eigen::Map<const Eigen::Vector3d>(&ph[(f * nm + m) * 3]));
            for (int c = 0; c < 3; ++c) d[c][f] = dl(c);
        }
        std::vector<std::vector<double>> s(3);
        for (int c = 0; c < 3; ++c)
            s[c] = butterworth_filtfilt(d[c], noisy.rate(), r.report.cutoff_hz, o.butterworth_order);
        for (std::size_t f = 0; f < nf; ++f) {
            if (!std::isfinite(d[0][f])) {
                EXPECT_EQ(r.take.present(f, m), noisy.present(f, m)) << m << " " << f;
                continue;
            }
            const Eigen::Vector3d want = Eigen::Map<const Eigen::Vector3d>(&ph[(f * nm + m) * 3]) +
                                         head[f] * Eigen::Vector3d(s[0][f], s[1][f], s[2][f]);
            EXPECT_LT((r.take.at(f, m) - want).norm(), 1e-4) << "marker " << m << " frame " << f;
            ++compared;
        }
    }
    EXPECT_GT(compared, nf * nm - 100);
    // The round did something: the noise went down.
    EXPECT_LT(rms(r.take, truth), 0.8 * rms(noisy, truth));
}

TEST(Denoising, SpikeSizesFollowTheirDefinition) {
    // The spike test written out: d from fits that leave the marker out, in
    // the reference pose's principal axes; r = |d - median d|, the median
    // per axis over the present samples of [f - w, f + w] other than f (the
    // mean of the middle two for an even count); the marker's limit from
    // the median of its r; per frame, the suspect furthest beyond its limit
    // is a spike of size r (the frame's other suspects are judged again
    // after it is taken out). With a low limit, samples that are outliers on
    // some axes only are judged too, where the sample's own rank in the
    // window falls among the middle ones.
    const Take truth = testing::make_face_take(400, 3.0);
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    Take noisy = testing::with_noise(truth, 31);
    for (std::size_t f = 30; f < 380; f += 25) noisy.at(f, (f * 7) % 30) += Eigen::Vector3d(9.0, -6.0, 4.0);
    for (std::size_t f = 150; f < 157; ++f) noisy.at(f, 11).setConstant(std::nan(""));
    const std::size_t nf = noisy.num_frames(), nm = noisy.num_markers();
    ASSERT_EQ(mesh.names(), noisy.names());
    const LocalPredictor pred(mesh, FrameMethod::kFit, NeighborWeighting::kUniform);
    Eigen::Matrix3d canon = Eigen::Matrix3d::Identity();
    {
        const RowMatrixX3d& ref = mesh.reference();
        const Eigen::RowVector3d mean = ref.colwise().mean();
        const Eigen::Matrix3d cov = (ref.rowwise() - mean).transpose() * (ref.rowwise() - mean);
        const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
        ASSERT_EQ(eig.info(), Eigen::Success);
        canon = eig.eigenvectors().transpose();
    }
    // d in canonical axes for every sample (NaN where missing).
    std::vector<Eigen::Vector3d> dc(nf * nm, Eigen::Vector3d::Constant(std::nan("")));
    for (std::size_t f = 0; f < nf; ++f) {
        Eigen::Matrix3d head;
        ASSERT_TRUE(head_rotation(noisy, mesh, f, &head));
        std::vector<double> ph(nm * 3);
        std::vector<int> counts(nm);
        pred.predict_all(noisy.positions_data() + f * nm * 3, ph.data(), counts.data(), nullptr, false);
        for (std::size_t m = 0; m < nm; ++m)
            if (noisy.present(f, m) && counts[m] >= 2)
                dc[f * nm + m] =
                        canon * (head.transpose() * (noisy.at(f, m) - Eigen::Map<const Eigen::Vector3d>(&ph[3 * m])));
    }
    DenoiseOptions low;
    low.spike_z = 0.5;
    low.spike_min = 0.0;
    for (const DenoiseOptions& o : {DenoiseOptions(), low}) {
        const DenoiseResult res = denoise(noisy, &mesh, o);
        const int w = std::max(res.report.half_width_frames, 2);
        // r for every sample, the limit per marker, and per frame the worst suspect.
        std::vector<double> r(nf * nm, std::nan("")), limit(nm, std::numeric_limits<double>::infinity());
        for (std::size_t m = 0; m < nm; ++m) {
            std::vector<double> valid;
            for (std::size_t f = 0; f < nf; ++f) {
                if (!std::isfinite(dc[f * nm + m](0))) continue;
                Eigen::Vector3d med;
                std::size_t n = 0;
                for (int c = 0; c < 3; ++c) {
                    std::vector<double> win;
                    for (std::ptrdiff_t g = static_cast<std::ptrdiff_t>(f) - w; g <= static_cast<std::ptrdiff_t>(f) + w;
                         ++g)
                        if (g >= 0 && g < static_cast<std::ptrdiff_t>(nf) && g != static_cast<std::ptrdiff_t>(f) &&
                            std::isfinite(dc[static_cast<std::size_t>(g) * nm + m](0)))
                            win.push_back(dc[static_cast<std::size_t>(g) * nm + m](c));
                    std::sort(win.begin(), win.end());
                    n = win.size();
                    if (n >= 2) med(c) = n % 2 ? win[n / 2] : 0.5 * (win[n / 2 - 1] + win[n / 2]);
                }
                if (n < 2) continue;
                r[f * nm + m] = (dc[f * nm + m] - med).norm();
                valid.push_back(r[f * nm + m]);
            }
            if (valid.size() < 10) continue;
            std::nth_element(valid.begin(), valid.begin() + static_cast<std::ptrdiff_t>(valid.size() / 2), valid.end());
            limit[m] = std::max(o.spike_z * valid[valid.size() / 2] / 1.5382, o.spike_min * mesh.mean_edge_length());
        }
        std::vector<std::vector<const Spike*>> reported(nf);
        for (const Spike& sp : res.report.spikes) reported[sp.frame].push_back(&sp);
        std::size_t checked = 0;
        for (std::size_t f = 0; f < nf; ++f) {
            int worst = -1;
            for (std::size_t m = 0; m < nm; ++m)
                if (std::isfinite(r[f * nm + m]) && r[f * nm + m] > limit[m] &&
                    (worst < 0 || r[f * nm + m] / limit[m] > r[f * nm + worst] / limit[worst]))
                    worst = static_cast<int>(m);
            // A suspect is a spike only in an excursion that comes back
            // (DenoiseOptions::reject_spikes): with the low limit, most
            // suspects are noise that does not. At the default limit every
            // suspect is a planted spike, which does.
            const bool default_limit = o.spike_z != low.spike_z;
            if (default_limit) {
                ASSERT_EQ(worst >= 0, !reported[f].empty()) << "frame " << f;
            }
            if (reported[f].empty()) continue;
            ASSERT_GE(worst, 0) << "frame " << f;
            const Spike* found = nullptr;
            for (const Spike* sp : reported[f]) {
                const std::size_t m = noisy.marker_index(sp->marker);
                EXPECT_GT(r[f * nm + m], limit[m]) << "frame " << f << " " << sp->marker;
                if (m == static_cast<std::size_t>(worst)) found = sp;
            }
            if (default_limit) {
                ASSERT_NE(found, nullptr) << "frame " << f << " marker " << worst;
                EXPECT_NEAR(found->size, r[f * nm + static_cast<std::size_t>(worst)], 1e-5) << "frame " << f;
            }
            ++checked;
        }
        // The planted spikes were found, at either limit.
        EXPECT_GE(checked, 14u);
    }
}

// The real case: on NoseMoCap both upper eyelids close over the last
// frames (Leye_Up moves 2 mm in the very last one). A change that does not
// come back is no spike, and no captured sample moves by more than the
// take's noise level.
TEST(Denoising, AnEyelidClosingAtTheTakesEndStaysWhereItIs) {
    const Take take = testing::animface_mm("Nose");
    const DenoiseResult r = denoise(take, nullptr);
    for (const Spike& s : r.report.spikes) ADD_FAILURE() << "spike at " << s.marker << " frame " << s.frame;
    EXPECT_GT(r.report.noise_level, 0.0);
    EXPECT_EQ(r.report.max_correction, r.report.noise_level);
    const std::size_t last = take.num_frames() - 1;
    for (const char* name : {"Leye_Up", "Reye_Up"}) {
        const std::size_t m = take.marker_index(name);
        for (std::size_t f = last - 10; f <= last; ++f)
            EXPECT_LE((r.take.at(f, m) - take.at(f, m)).norm(), r.report.max_correction) << name << " frame " << f;
    }
    double worst = 0.0;
    for (std::size_t f = 0; f < take.num_frames(); ++f)
        for (std::size_t m = 0; m < take.num_markers(); ++m)
            worst = std::max(worst, (r.take.at(f, m) - take.at(f, m)).norm());
    EXPECT_LE(worst, r.report.max_correction);
    // The cutoff chosen from the noise filters the take's real motion hardly
    // at all: even without the bound, almost no sample would move by more
    // than the noise, so that few are suspects.
    EXPECT_LT(r.report.suspect_samples, take.num_frames() * take.num_markers() / 500);
    DenoiseOptions unbounded;
    unbounded.max_correction = std::numeric_limits<double>::infinity();
    EXPECT_LT(samples_moved_more_than(denoise(take, nullptr, unbounded).take, take, r.report.noise_level),
              take.num_frames() * take.num_markers() / 500);
    // The mean window's fixed cutoff, unbounded, changes the same take by far
    // more than its noise, and most samples by more than it: it filters the
    // face's motion.
    DenoiseOptions fixed = unbounded;
    fixed.cutoff_choice = CutoffChoice::kMeanWindow;
    const DenoiseResult u = denoise(take, nullptr, fixed);
    EXPECT_TRUE(u.report.suspects.empty());
    EXPECT_GT(samples_moved_more_than(u.take, take, 10.0 * r.report.noise_level), 0u);
    EXPECT_GT(samples_moved_more_than(u.take, take, r.report.noise_level), take.num_frames() * take.num_markers() / 2);
}

// A default clean of `take` reports no spike of `marker` over frames
// [first, last], all captured, and moves none of them beyond the bound.
void expect_no_spike_over(const Take& take, const std::string& marker, std::size_t first, std::size_t last) {
    const std::size_t m = take.marker_index(marker);
    const CleanResult r = clean(take);
    const DenoiseReport& rep = r.report.denoise;
    for (const Spike& s : rep.spikes)
        if (s.marker == marker && s.frame >= first && s.frame <= last) ADD_FAILURE() << "spike at frame " << s.frame;
    for (std::size_t f = first; f <= last; ++f) {
        ASSERT_TRUE(take.present(f, m)) << "frame " << f;
        EXPECT_LE((r.take.at(f, m) - take.at(f, m)).norm(), rep.max_correction + 1e-9) << "frame " << f;
    }
}

// A spike of `dx` along x planted into `marker` at frame f of `take` is found.
void expect_planted_spike_found(Take take, const std::string& marker, std::size_t f, double dx) {
    const std::size_t m = take.marker_index(marker);
    ASSERT_TRUE(take.present(f, m));
    take.at(f, m).x() += dx;
    const DenoiseReport rep = clean(take).report.denoise;
    EXPECT_TRUE(std::any_of(rep.spikes.begin(), rep.spikes.end(),
                            [&](const Spike& s) { return s.marker == marker && s.frame == f; }))
            << marker << " at frame " << f;
}

// No spike of `marker` over [first, last] of `take` (expect_no_spike_over),
// while a 60 mm spike planted there at frame `planted` is found.
void expect_no_spike_yet_a_planted_one_found(const Take& take, const std::string& marker, std::size_t first,
                                             std::size_t last, std::size_t planted) {
    expect_no_spike_over(take, marker, first, last);
    expect_planted_spike_found(take, marker, planted, 60.0);
}

// Real body takes (c3d.org), cleaned with the defaults, where the
// neighbours' estimates are poor and d strays on its own. In
// Walking_Hybrid_2 the file hands the label L_THIGH_3#2 to another marker
// 150 mm away at frame 511: a jump onto another line of motion, which does
// not come back. In Capture0003 the left ankle is mid-stride in the first
// frames, moving farther than the spike limit a frame, but along its
// motion. In pc_real, LSK3's last sample before the take's last 4 frames
// (an edge gap the fill extrapolates) is on its line of 60 mm a frame: a
// fill's estimate beside it is no evidence of a spike. None is a spike, and
// no captured sample there moves by more than the bound; a spike planted
// into the same trajectory is still found.
TEST(Denoising, AJumpOntoAnotherLineOrAFastStartIsNoSpike) {
    const std::string dir = std::string(FACECAP_SHARED_DIR) + "/data/c3d-org-samples/";
    FACECAP_REQUIRE_SHARED(dir);
    struct Case {
        const char* file;
        const char* marker;
        std::size_t first, last;
    };
    for (const Case& c :
         {Case{"sample_26/Walking_Hybrid_2.c3d", "L_THIGH_3#2", 503, 511},
          Case{"sample_26/Capture0003.c3d", "l_ankle", 0, 2}, Case{"sample_02/pc_real.c3d", "LSK3", 84, 84}}) {
        SCOPED_TRACE(c.file);
        expect_no_spike_over(io::read(dir + c.file), c.marker, c.first, c.last);
    }
    expect_planted_spike_found(io::read(dir + "sample_26/Walking_Hybrid_2.c3d"), "L_THIGH_3#2", 300, 60.0);
}

// c3d.org's Basketball: pLeftCSI moves 3-7 mm a frame over frames 530-537,
// then jumps 57 mm at 538 and goes on from there at 18-33 mm a frame. Its
// samples at 536-537 continue the motion before them (537 is 2.3 mm from
// where it carries 536, about one noise level); d and the cubic between 535
// and 538 are off there because the trajectory jumps after them. Taken for a
// spike, 537 was "repaired" 36 mm, halfway across the jump. No spike, no
// captured sample there moves by more than the bound, and a 60 mm spike
// planted into the same stretch is still found.
TEST(Denoising, ARunThatGoesOnWithItsMotionUpToAJumpIsNoSpike) {
    const std::string path = std::string(FACECAP_SHARED_DIR) + "/data/c3d-org-samples/sample_34/Basketball.c3d";
    FACECAP_REQUIRE_SHARED(path);
    expect_no_spike_yet_a_planted_one_found(io::read(path), "pLeftCSI", 530, 545, 533);
}

// c3d.org's golfswing1 (107.5 Hz): Channel805 swings through frames 381-391
// in a smooth wobble, its velocity turning from (-5, 6, -11) to (-7, -14, 2)
// and on to (-10, 23, -29) mm a frame, by 6-16 mm a frame that change
// smoothly from one frame to the next. Over frames 385-388 it
// bends 39 mm off the straight line between its samples at 384 and 389, and
// d (its neighbours on the golfer do not wobble) is off as far: that run was
// "repaired" by up to 74 mm, which put a 60 mm dip into the swing. On its
// own smooth path (the cubic through 384 and 389 at the velocities there)
// it stays within 8 mm. No spike, and no captured sample there moves by more
// than the bound; a 60 mm spike planted into the wobble is still found.
TEST(Denoising, AFastSmoothSwingIsNoSpike) {
    const std::string path = std::string(FACECAP_SHARED_DIR) + "/data/c3d-org-samples/sample_13/golfswing1.c3d";
    FACECAP_REQUIRE_SHARED(path);
    expect_no_spike_yet_a_planted_one_found(io::read(path), "Channel805", 381, 391, 385);
}

// A spike's repair must mend it, not trade one wrong value for another.
// c3d.org PlugInC3D (60 Hz) holds Plug-in Gait's virtual points: LFEA and
// LTIL jitter by 20-47 mm a frame in stance, and the neighbours' estimate
// of them is poor. Their "repairs" moved LTIL 109 by 59 mm to 39-48 mm
// from both of its samples beside it, which stayed as captured (the
// midpoint it was judged by skipped them as spikes, whose own repairs
// failed), and LTIL 116, LFEA 51, 106 and LTIL 186 by 36-42 mm to 18-22 mm
// off the line between their samples beside them, where they had been
// 19-31 mm off. arthuman-sample's frame 0 is junk (every one of its 63
// markers 118-1250 mm from frame 1, after which they move 0.1-1.1 mm a
// frame), and so are the neighbours' estimates there: 5 of its samples
// were moved by 0.3-2.1 cm, hundreds of millimetres off still. Every
// sample a clean moves beyond the bound ends at most half as far from the
// line between the nearest samples it leaves as they were (or within three
// noise levels of it); those five stay as captured.
TEST(Denoising, ASpikeRepairMustMendTheSample) {
    const std::string dir = std::string(FACECAP_SHARED_DIR) + "/data/c3d-org-samples/";
    FACECAP_REQUIRE_SHARED(dir);
    const Take take = io::read(dir + "sample_09/PlugInC3D.c3d");
    const CleanResult r = clean(take);
    const DenoiseReport& rep = r.report.denoise;
    auto unmoved = [&](long f, std::size_t m) {
        return f >= 0 && f < static_cast<long>(take.num_frames()) && take.present(f, m) && r.take.present(f, m) &&
               (r.take.at(f, m) - take.at(f, m)).norm() <= rep.max_correction + 1e-9;
    };
    std::size_t repairs = 0;
    for (std::size_t m = 0; m < take.num_markers(); ++m)
        for (std::size_t f = 0; f < take.num_frames(); ++f) {
            if (!take.present(f, m) || !r.take.present(f, m) || unmoved(static_cast<long>(f), m)) continue;
            long before = static_cast<long>(f) - 1, after = static_cast<long>(f) + 1;
            while (before >= static_cast<long>(f) - 5 && !unmoved(before, m)) --before;
            while (after <= static_cast<long>(f) + 5 && !unmoved(after, m)) ++after;
            ASSERT_TRUE(unmoved(before, m) && unmoved(after, m)) << take.names()[m] << " " << f;
            const double t = static_cast<double>(static_cast<long>(f) - before) / static_cast<double>(after - before);
            const Eigen::Vector3d line = (1 - t) * take.at(before, m) + t * take.at(after, m);
            EXPECT_LE((r.take.at(f, m) - line).norm(),
                      std::max(0.5 * (take.at(f, m) - line).norm(), 3.0 * rep.noise_level))
                    << take.names()[m] << " " << f << " moved by " << (r.take.at(f, m) - take.at(f, m)).norm();
            ++repairs;
        }
    EXPECT_GE(repairs, 1u);  // LFEA 46, 27 mm off the line between 45 and 47, ends 3 mm off it
    for (const auto& [marker, f] :
         std::vector<std::pair<std::string, std::size_t>>{{"LTIL", 116}, {"LFEA", 51}, {"LFEA", 106}, {"LTIL", 186}})
        EXPECT_EQ(r.take.at(f, take.marker_index(marker)), take.at(f, take.marker_index(marker))) << marker << " " << f;
    const Take art = io::read(dir + "sample_00/Advanced Realtime Tracking GmbH/arthuman-sample.c3d");
    const CleanResult ra = clean(art);
    for (std::size_t m = 0; m < art.num_markers(); ++m)
        if (art.present(0, m)) {
            EXPECT_EQ(ra.take.at(0, m), art.at(0, m)) << art.names()[m];
        }
}

// Noise added to a real take: the cutoff chosen from the take's own noise
// removes it better than the mean window's fixed cutoff (both error and
// shape), measures that noise, and drops as the noise grows.
TEST(Denoising, TheCutoffFromTheNoiseRemovesNoiseAddedToARealTakeBetterThanTheFixedOne) {
    const Take truth = testing::animface_mm("Nose");
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    auto noisy_by = [&](double sigma) {
        Take t = truth;
        std::mt19937 gen(17);
        std::normal_distribution<double> n(0.0, sigma);
        for (double& v : t.positions()) v += n(gen);
        return t;
    };
    const Take noisy = noisy_by(1.0);
    DenoiseOptions fixed;
    fixed.cutoff_choice = CutoffChoice::kMeanWindow;
    const DenoiseResult chosen = denoise(noisy, &mesh), reference = denoise(noisy, &mesh, fixed);
    EXPECT_LT(rms(chosen.take, truth), rms(reference.take, truth) - 0.02);
    EXPECT_LT(edge_rms(chosen.take, truth, mesh), edge_rms(reference.take, truth, mesh));
    EXPECT_LT(rms(chosen.take, truth), 0.45 * rms(noisy, truth));
    // d's noise: the sample's own, partly followed by its estimate (the marker is in its neighbours' frames).
    EXPECT_GT(chosen.report.d_noise, 0.7);
    EXPECT_LT(chosen.report.d_noise, 1.2);
    EXPECT_GT(chosen.report.cutoff_hz, 0.5);
    EXPECT_LT(chosen.report.cutoff_hz, reference.report.cutoff_hz);
    // The correction that noise explains bounds it, not the noise level alone.
    EXPECT_GT(chosen.report.max_correction, chosen.report.noise_level);
    EXPECT_EQ(chosen.report.max_correction, chosen.report.noise_correction);
    EXPECT_LT(chosen.report.suspect_samples, truth.num_frames() * truth.num_markers() / 1000);
    const DenoiseResult quieter = denoise(noisy_by(0.1), &mesh);
    EXPECT_GT(quieter.report.cutoff_hz, chosen.report.cutoff_hz);
}

// A correction beyond max_correction leaves the sample as captured and is
// reported as a run of suspects of one marker.
TEST(Denoising, LargeCorrectionsAreSuspectsLeftAsCaptured) {
    const Take truth = testing::make_face_take(240, 2.0);
    Take t = truth;
    std::mt19937 rng(5);
    std::normal_distribution<double> noise(0.0, 0.2);
    for (std::size_t f = 0; f < t.num_frames(); ++f)
        for (std::size_t m = 0; m < t.num_markers(); ++m)
            for (int c = 0; c < 3; ++c) t.at(f, m)(c) += noise(rng);
    // A slow bump of 3 mm over 12 frames: no spike, but far beyond the noise.
    for (std::size_t f = 100; f < 112; ++f)
        t.at(f, 8).z() += 3.0 * std::sin(M_PI * static_cast<double>(f - 100) / 12.0);
    const DenoiseResult r = denoise(t, nullptr);
    EXPECT_GT(r.report.noise_level, 0.5);  // the 3-D second difference of 0.2 mm noise: about 3.77 x 0.2
    EXPECT_LT(r.report.noise_level, 1.0);
    bool found = false;
    for (const Suspect& s : r.report.suspects) {
        EXPECT_EQ(s.kind, SuspectKind::kLargeCorrection);
        EXPECT_GT(s.largest, r.report.max_correction);
        for (std::size_t f = s.first; f < s.first + s.length; ++f)
            EXPECT_EQ(r.take.at(f, t.marker_index(s.marker)), t.at(f, t.marker_index(s.marker)))
                    << s.marker << " " << f;
        found |= s.marker == "M12" && s.first >= 100 && s.first < 112;
    }
    EXPECT_TRUE(found);
    std::size_t in_runs = 0;
    for (const Suspect& s : r.report.suspects) in_runs += s.length;
    EXPECT_EQ(in_runs, r.report.suspect_samples);
    DenoiseOptions bad;
    bad.max_correction = -1.0;
    EXPECT_THROW(denoise(t, nullptr, bad), std::invalid_argument);
}

TEST(Denoising, WindowsDoNotSpreadGaps) {
    Take t = testing::make_face_take(100);
    for (std::size_t f = 40; f < 50; ++f) t.at(f, 14).setConstant(std::nan(""));
    const DenoiseResult r = denoise(t, nullptr, {});
    for (std::size_t f = 0; f < 100; ++f) EXPECT_EQ(r.take.present(f, 14), f < 40 || f >= 50) << f;
    EXPECT_LT(testing::max_abs_diff(r.take, t), 1e-6);
}

TEST(Denoising, SmoothSeriesIgnoresMissingSamples) {
    const std::vector<double> x{1.0, 2.0, std::nan(""), 4.0, 5.0};
    const std::vector<double> m = smooth_series(x, "mean", 1);
    EXPECT_DOUBLE_EQ(m[0], 1.5);
    EXPECT_DOUBLE_EQ(m[1], 1.5);
    EXPECT_DOUBLE_EQ(m[2], 3.0);
    EXPECT_DOUBLE_EQ(m[4], 4.5);
    const std::vector<double> s = smooth_series({0, 1, 4, 9, 16, 25, 36}, "savgol", 2, 2);
    for (std::size_t i = 0; i < s.size(); ++i) EXPECT_NEAR(s[i], double(i * i), 1e-9);  // exact on a parabola
    EXPECT_THROW(smooth_series(x, "median", 1), std::invalid_argument);
}

TEST(Denoising, ButterworthKeepsDcAndRemovesHighFrequency) {
    std::vector<double> x(400);
    for (std::size_t i = 0; i < x.size(); ++i) x[i] = 5.0 + std::sin(2 * M_PI * 40.0 * i / 120.0);
    const std::vector<double> y = butterworth_filtfilt(x, 120.0, 4.0, 4);
    for (std::size_t i = 50; i < 350; ++i) EXPECT_NEAR(y[i], 5.0, 0.01);
    EXPECT_THROW(butterworth_filtfilt(x, 120.0, 70.0), std::invalid_argument);
    EXPECT_THROW(butterworth_filtfilt(x, 120.0, 4.0, 3), std::invalid_argument);
}

}  // namespace
}  // namespace facecap_pcl
