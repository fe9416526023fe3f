// SPDX-License-Identifier: MIT
// facecap_pcl tests: clean(), the stages in order, and its fast preset.
#include <gtest/gtest.h>

#include <cmath>

#include "facecap_pcl/denoising.h"
#include "facecap_pcl/gap_filling.h"
#include "facecap_pcl/labeling.h"
#include "facecap_pcl/pipeline.h"
#include "test_util.h"

namespace facecap_pcl {
namespace {

// `truth` with marker 14 back as a fragment after an 11-frame gap, and a
// 10-frame gap in marker 3 (the pipeline tests' damaged take).
Take fragmented_take(const Take& truth) {
    Take t = truth;
    testing::fragment_after_gap(t, 14, 50, 60, 239, "*1");
    for (std::size_t f = 100; f < 110; ++f) t.at(f, 3).setConstant(std::nan(""));
    return t;
}

TEST(Pipeline, CleansAFragmentedNoisyTake) {
    const Take truth = testing::make_face_take(240, 3.0);
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    const Take t = fragmented_take(truth);
    const CleanResult r = clean(t, &mesh, {});
    EXPECT_TRUE(r.report.labeled && r.report.filled && r.report.denoised);
    EXPECT_EQ(r.report.missing_after, 0u);
    EXPECT_EQ(r.report.label.assignments.size(), 1u);
    EXPECT_EQ(r.report.fill.filled, 11u + 10u);
    EXPECT_LT(testing::max_abs_diff(r.take, truth), 0.5);
    EXPECT_EQ(r.take.flag(55, 14), kFilled | kFiltered);
    EXPECT_EQ(r.take.flag(150, 14), kLabeled | kFiltered);
    CleanOptions none;
    none.label = none.fill = none.denoise = false;
    const CleanResult n = clean(t, &mesh, none);
    EXPECT_EQ(testing::max_abs_diff(n.take, t), 0.0);
}

// The preview preset: one smoothing round, the neutral-reference fill, no
// swap check and no spike test, and fragments still re-attached. The same
// damaged take through the defaults undoes the swap and drops the spike.
TEST(Pipeline, FastPresetSkipsTheSwapAndSpikePassesAndStillCleans) {
    const Take truth = testing::make_face_take(240, 3.0);
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    Take t = fragmented_take(truth);
    for (std::size_t f = 30; f <= 45; ++f) {
        const Eigen::Vector3d a = t.at(f, 20);
        t.at(f, 20) = t.at(f, 21);
        t.at(f, 21) = a;
    }
    t.at(180, 7) += Eigen::Vector3d(0.0, 0.0, 1.5 * mesh.mean_edge_length());
    const CleanResult full = clean(t, &mesh, {});
    EXPECT_EQ(full.report.label.swaps.size(), 1u);
    EXPECT_GE(full.report.denoise.spikes_removed, 1u);
    EXPECT_EQ(full.report.denoise.iterations, 5);

    const CleanResult fast = clean(t, &mesh, CleanOptions::fast());
    EXPECT_TRUE(fast.report.label.swaps.empty());
    EXPECT_EQ(fast.report.denoise.spikes_removed, 0u);
    EXPECT_EQ(fast.report.denoise.iterations, 1);
    EXPECT_EQ(fast.report.label.assignments.size(), 1u);
    EXPECT_EQ(fast.report.missing_after, 0u);
    // The filled gap and the fragment's stretch, away from the swap and the spike.
    for (std::size_t f : {55, 105, 150})
        for (std::size_t m : {3, 14}) EXPECT_LT((fast.take.at(f, m) - truth.at(f, m)).norm(), 0.5) << f << " " << m;
    // It is the stages as documented, run one after the other.
    LabelOptions lo;
    lo.fix_swaps = false;
    GapFillOptions fo;
    fo.method = "local_neutral";
    DenoiseOptions dn;
    dn.iterations = 1;
    dn.reject_spikes = false;
    const DenoiseResult staged = denoise(fill_gaps(label(t, &mesh, lo).take, &mesh, fo).take, &mesh, dn);
    EXPECT_EQ(testing::max_abs_diff(fast.take, staged.take), 0.0);
}

}  // namespace
}  // namespace facecap_pcl
