// SPDX-License-Identifier: MIT
// facecap_pcl tests: detail::FrameMemo, the per-frame answers the labeling keeps across its rounds.
#include <gtest/gtest.h>

#include "detail/frame_memo.h"

namespace facecap_pcl {
namespace {

TEST(FrameMemo, KeepsAnAnswerUntilItsFrameChanges) {
    // The labeling keeps the deformation at a gap's ends this way, across
    // its rounds: a stale answer after a join would change what it finds.
    detail::FrameMemo<int> memo(4, 3, 2);
    int made = 0;
    auto make = [&](int* v) {
        *v = 100 + ++made;
        return true;
    };
    int v = 0;
    ASSERT_TRUE(memo.get(0, 1, 2, &v, make));
    EXPECT_EQ(v, 101);
    v = 0;
    EXPECT_TRUE(memo.get(0, 1, 2, &v, make));
    EXPECT_EQ(v, 101);
    EXPECT_EQ(made, 1);
    // Another key of the frame, another frame, another thread: their own.
    memo.get(0, 1, 0, &v, make);
    memo.get(0, 2, 2, &v, make);
    memo.get(1, 1, 2, &v, make);
    EXPECT_EQ(made, 4);
    // The frame changes: both threads make its answers again, the other frame's stay.
    memo.changed(1);
    EXPECT_TRUE(memo.get(0, 1, 2, &v, make));
    EXPECT_EQ(v, 105);
    memo.get(1, 1, 2, &v, make);
    memo.get(0, 2, 2, &v, make);
    EXPECT_EQ(made, 6);
    // No answer is kept too, and leaves the output alone.
    int none = 0;
    auto fail = [&](int*) {
        ++none;
        return false;
    };
    v = -1;
    EXPECT_FALSE(memo.get(0, 3, 1, &v, fail));
    EXPECT_FALSE(memo.get(0, 3, 1, &v, fail));
    EXPECT_EQ(none, 1);
    EXPECT_EQ(v, -1);
    // Beyond its capacity a thread starts again, with the same answers.
    detail::FrameMemo<int> small(4, 1, 1, 1);
    int k = 0;
    auto count = [&](int* x) {
        ++k;
        *x = 7;
        return true;
    };
    small.get(0, 0, 0, &v, count);
    small.get(0, 1, 0, &v, count);
    small.get(0, 2, 0, &v, count);  // over capacity: dropped, made again below
    EXPECT_TRUE(small.get(0, 0, 0, &v, count));
    EXPECT_EQ(v, 7);
    EXPECT_EQ(k, 4);
}

}  // namespace
}  // namespace facecap_pcl
