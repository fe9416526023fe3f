// SPDX-License-Identifier: MIT
// facecap_pcl (private): the labeler's fragments, its probe index, and what its incremental rounds keep between rounds.
#pragma once

#include <cstddef>
#include <cstdint>
#include <limits>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include "facecap_pcl/take.h"

namespace facecap_pcl {
namespace detail {

/// A run of frames [first, last].
using Run = std::pair<std::size_t, std::size_t>;
/// A fragment (index into the fragments) as a mesh marker.
using Candidate = std::pair<std::size_t, int>;

/// An unlabeled fragment of the take: its column, its present frames.
struct Fragment {
    std::size_t column = 0;
    std::vector<std::size_t> frames;
    bool assigned = false;
    // The best candidate seen, for the rejection report.
    std::string reason = "no marker estimate within the threshold at any probe frame";
    int nearest = -1;
    double nearest_mean = std::numeric_limits<double>::quiet_NaN();
    // Each mesh marker it was judged against, with the latest finite mean
    // distance: the join's margin over the runner-up (LabelAssignment::margin).
    std::vector<std::pair<int, double>> judged;
};

/// The whole-span check of a fragment as a marker.
struct Evaluation {
    bool ok = false;
    double mean = std::numeric_limits<double>::quiet_NaN();
    std::string reason;
};

/// A probe frame: one of a fragment's every `stride`-th frames, or its last.
struct Probe {
    std::size_t frame = 0;
    std::vector<std::size_t> present;  ///< fragments present at the frame, by column
    int owners = 0;                    ///< unassigned fragments whose frame it is
    std::vector<Candidate> found;      ///< what its last search found
};

/// The probe index: the probes in frame order and the probes each fragment
/// owns; the fragments in order of their first frame, and the longest span,
/// for finding the fragments near a joined span.
struct ProbeIndex {
    std::vector<Probe> probes;
    std::vector<std::vector<std::size_t>> probes_of;
    std::vector<std::size_t> by_first;
    std::size_t longest = 0;
};

/// The probe index of `frags` (their every `stride`-th frame and their
/// last), with the fragments present at each probe read from `take`.
ProbeIndex build_probe_index(const Take& take, const std::vector<Fragment>& frags, std::size_t stride);

/// What the rounds keep from one round to the next, to search again only the
/// probes, and judge again only the pairs, whose window a join changed
/// (labeling_rounds.cpp says why that is the same as redoing everything).
class IncrementalRounds {
public:
    IncrementalRounds(std::size_t probes, std::size_t fragments, std::size_t markers);

    /// Every window counts as changed since the last round (the rounds of
    /// detail::label_redoing_rounds).
    void redo_everything(int round);
    /// The probes to search now, in frame order.
    std::vector<std::size_t> probes_to_search(const std::vector<Probe>& probes);
    /// Probe q was searched, and found a pair or not.
    void searched(std::size_t q, bool found) { holds_[q] = found; }
    /// Probe q has no unassigned owner any more.
    void released(std::size_t q) { holds_[q] = 0; }
    /// The pairs found now that are to be judged, in probe order.
    std::vector<Candidate> pairs_to_judge(const std::vector<Probe>& probes, const std::vector<Fragment>& frags,
                                          int round);
    /// Pair c was judged ev in `round`.
    void judged(const Candidate& c, int round, const Evaluation& ev) { judged_[pair_key(c)] = {round, ev}; }
    /// The windows the spans joined in `round` reach, within `reach` frames
    /// (continuity_s), are marked changed.
    void mark_changed_windows(const std::vector<Run>& joined, const ProbeIndex& index,
                              const std::vector<Fragment>& frags, std::size_t reach, int round);

private:
    std::size_t pair_key(const Candidate& p) const { return p.first * mm_ + static_cast<std::size_t>(p.second); }

    std::size_t mm_;
    std::vector<std::size_t> dirty_;
    std::vector<std::uint8_t> is_dirty_, holds_;
    // Per (fragment, marker): the round it was last met while listing a
    // round's pairs, and its last judgement (round, evaluation).
    std::vector<int> met_;
    std::vector<int> changed_near_;  // the last round that changed a fragment's window
    std::unordered_map<std::size_t, std::pair<int, Evaluation>> judged_;
};

}  // namespace detail
}  // namespace facecap_pcl
