// SPDX-License-Identifier: MIT
// facecap_pcl: the labeler's probe index and the bookkeeping of its incremental rounds.
#include "detail/labeling_rounds.h"

#include <algorithm>

namespace facecap_pcl {
namespace detail {
namespace {

// The fragments in order of their first frame, and the longest span.
void order_by_first(const std::vector<Fragment>& frags, ProbeIndex& index) {
    index.by_first.resize(frags.size());
    for (std::size_t k = 0; k < frags.size(); ++k) {
        index.by_first[k] = k;
        index.longest = std::max(index.longest, frags[k].frames.back() - frags[k].frames.front());
    }
    std::stable_sort(index.by_first.begin(), index.by_first.end(),
                     [&](std::size_t a, std::size_t b) { return frags[a].frames.front() < frags[b].frames.front(); });
}

// Probe frames: each fragment's every `stride`-th frame and its last, one
// probe a frame, owned by the fragments it is a probe frame of.
void place_probes(const std::vector<Fragment>& frags, std::size_t stride, ProbeIndex& index) {
    index.probes_of.resize(frags.size());
    std::vector<std::pair<std::size_t, std::size_t>> at;  // (frame, fragment)
    for (std::size_t k = 0; k < frags.size(); ++k) {
        const auto& fr = frags[k].frames;
        for (std::size_t q = 0; q < fr.size(); q += stride) at.emplace_back(fr[q], k);
        if ((fr.size() - 1) % stride != 0) at.emplace_back(fr.back(), k);
    }
    std::sort(at.begin(), at.end());
    for (const auto& [f, k] : at) {
        if (index.probes.empty() || index.probes.back().frame != f) index.probes.emplace_back().frame = f;
        ++index.probes.back().owners;
        index.probes_of[k].push_back(index.probes.size() - 1);
    }
}

// The fragments present at each probe frame: a sweep in time order.
void list_present_fragments(const Take& take, const std::vector<Fragment>& frags, ProbeIndex& index) {
    std::vector<std::size_t> active;
    std::size_t next = 0;
    for (Probe& pr : index.probes) {
        while (next < index.by_first.size() && frags[index.by_first[next]].frames.front() <= pr.frame)
            active.push_back(index.by_first[next++]);
        active.erase(std::remove_if(active.begin(), active.end(),
                                    [&](std::size_t k) { return frags[k].frames.back() < pr.frame; }),
                     active.end());
        for (std::size_t k : active)
            if (take.unlabeled_present(pr.frame, frags[k].column)) pr.present.push_back(k);
        std::sort(pr.present.begin(), pr.present.end(),
                  [&](std::size_t a, std::size_t b) { return frags[a].column < frags[b].column; });
    }
}

}  // namespace

ProbeIndex build_probe_index(const Take& take, const std::vector<Fragment>& frags, std::size_t stride) {
    ProbeIndex index;
    order_by_first(frags, index);
    place_probes(frags, stride, index);
    list_present_fragments(take, frags, index);
    return index;
}

// The rounds, done incrementally. A probe at frame f reads the labeled take
// only within `horizon` frames of f, and a whole-span check only within
// `horizon` frames of its fragment's span: what a round found there holds
// until a round joins a fragment whose span meets that window. Each round
// searches again only the probes, and judges again only the pairs, whose
// window changed; the rest would find and judge the same (a pair judged
// fit that was not joined either lost its fragment or now overlaps), so
// the outcome is that of searching and judging everything every round.
//
// Kept as the rounds go, so that what a round must search again, the
// pairs it lists and the fragments it changed cost in proportion to what
// it joined (and a byte per probe), not a pass over every probe's and
// fragment's records: a long take needs a round per few seconds of it,
// so such passes would cost the square of its length.
//  - dirty: the probes whose window changed since their last search
//    (all, at first);
//  - holds: the probes that some unassigned fragment owns and whose last
//    search found a pair (the others list none);
//  - the probe index's by_first and longest, for the fragments near a
//    joined span.
IncrementalRounds::IncrementalRounds(std::size_t probes, std::size_t fragments, std::size_t markers)
    : mm_(markers),
      dirty_(probes),
      is_dirty_(probes, 1),
      holds_(probes, 0),
      met_(fragments * markers, -1),
      changed_near_(fragments, -1) {
    for (std::size_t q = 0; q < probes; ++q) dirty_[q] = q;
}

void IncrementalRounds::redo_everything(int round) {
    dirty_.clear();
    for (std::size_t q = 0; q < is_dirty_.size(); ++q) is_dirty_[q] = 1, dirty_.push_back(q);
    std::fill(changed_near_.begin(), changed_near_.end(), round);
}

// Probe frames still owned by an unassigned fragment and not searched
// since their window changed: searched again. (A probe no fragment owns
// any more is never searched again.)
std::vector<std::size_t> IncrementalRounds::probes_to_search(const std::vector<Probe>& probes) {
    std::vector<std::size_t> to_search;
    for (std::size_t q : dirty_) {
        is_dirty_[q] = 0;
        if (probes[q].owners > 0) to_search.push_back(q);
    }
    dirty_.clear();
    std::sort(to_search.begin(), to_search.end());
    return to_search;
}

// The pairs found now, each once, in probe order (as a full search would
// list them): judged again where their fragment's window changed since
// their last judgement, and those never judged.
std::vector<Candidate> IncrementalRounds::pairs_to_judge(const std::vector<Probe>& probes,
                                                         const std::vector<Fragment>& frags, int round) {
    std::vector<Candidate> pairs;
    for (std::size_t q = 0; q < probes.size(); ++q) {
        if (!holds_[q]) continue;
        const Probe& pr = probes[q];
        for (const auto& pair : pr.found) {
            const std::size_t key = pair_key(pair);
            if (frags[pair.first].assigned || met_[key] == round) continue;
            met_[key] = round;
            const auto it = judged_.find(key);
            if (it == judged_.end() || it->second.first <= changed_near_[pair.first]) pairs.push_back(pair);
        }
    }
    return pairs;
}

// Marks the windows the joined spans reach: the probes within `reach`
// frames of a span, the fragments whose span comes within `reach`.
void IncrementalRounds::mark_changed_windows(const std::vector<Run>& joined, const ProbeIndex& index,
                                             const std::vector<Fragment>& frags, std::size_t reach, int round) {
    for (const Run& j : joined) {
        const std::size_t lo = j.first > reach ? j.first - reach : 0, hi = j.second + reach;
        auto it = std::lower_bound(index.probes.begin(), index.probes.end(), lo,
                                   [](const Probe& p, std::size_t f) { return p.frame < f; });
        for (; it != index.probes.end() && it->frame <= hi; ++it) {
            const std::size_t q = static_cast<std::size_t>(it - index.probes.begin());
            if (!is_dirty_[q]) is_dirty_[q] = 1, dirty_.push_back(q);
        }
    }
    // A fragment whose window meets a joined span starts at most
    // reach + longest frames before the span and ends at most reach after.
    const std::size_t longest = index.longest;
    for (const Run& j : joined) {
        const std::size_t from = j.first > reach + longest ? j.first - reach - longest : 0;
        auto it = std::lower_bound(index.by_first.begin(), index.by_first.end(), from,
                                   [&](std::size_t k, std::size_t f) { return frags[k].frames.front() < f; });
        for (; it != index.by_first.end() && frags[*it].frames.front() <= j.second + reach; ++it) {
            const std::size_t k = *it;
            if (frags[k].assigned || changed_near_[k] == round) continue;
            const std::size_t lo = frags[k].frames.front() > reach ? frags[k].frames.front() - reach : 0;
            const std::size_t hi = frags[k].frames.back() + reach;
            if (j.first <= hi && j.second >= lo) changed_near_[k] = round;
        }
    }
}

}  // namespace detail
}  // namespace facecap_pcl
