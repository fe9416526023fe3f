// SPDX-License-Identifier: MIT
// facecap_pcl: labeling of unlabeled fragments (Park 2010 §4.2).
#pragma once

#include <string>
#include <vector>

#include "facecap_pcl/marker_mesh.h"
#include "facecap_pcl/progress.h"
#include "facecap_pcl/take.h"

namespace facecap_pcl {

/// Options for label.
struct LabelOptions {
    /// A fragment is a candidate for a missing marker when it lies closer to
    /// the marker's neighbor estimate than this x the mean edge length of the
    /// marker mesh (the paper's 50%).
    double threshold_ratio = 0.5;
    /// A candidate is accepted only if its mean distance to the estimate over
    /// its whole span is at most this x the mean edge length (true matches on
    /// the AnimFace takes stay under 0.2)...
    double accept_ratio = 0.25;
    /// ...at most this fraction of its samples lie farther than the threshold...
    double max_outlier_fraction = 0.1;
    /// ...and at least this fraction of its samples, and min_evidence_frames
    /// of them, could be checked (the marker had enough present neighbors
    /// there). Others wait for a later round, when more neighbors may be labeled.
    double min_evidence = 0.2;
    int min_evidence_frames = 5;
    /// Neighbors needed for an estimate.
    int min_neighbors = 2;
    /// Each fragment is probed for candidates at least this often (seconds).
    double probe_interval_s = 0.1;
    /// A marker's local deformation d = p - p^ persists across a gap (as in
    /// gap filling): the expected position is p^ + d, with d taken from the
    /// marker's labeled samples next to the gap if they are at most this many
    /// seconds away (interpolated when both sides have one). 0: the paper's
    /// plain estimate p^.
    double continuity_s = 3.0;
    /// Detect and undo swaps between labeled markers first.
    bool fix_swaps = true;
    /// The swap check's screen: it checks every swap_check_stride-th frame
    /// and the frames where a trajectory breaks (a captured run ends, or a
    /// marker steps more than the threshold in a frame), then every frame
    /// within swap_check_stride - 1 of a checked frame with a marker far from
    /// its estimate, spreading on while there is one. What it checks
    /// gets the same verdict as without the screen; it can miss only a swap
    /// shorter than swap_check_stride frames between two markers that are
    /// within the threshold of each other at both its ends. 1: every frame.
    int swap_check_stride = 8;
    std::string frame_method = "fit";
    std::string weighting = "residual";
    /// Each round joins the fragments it can; the next searches and judges
    /// again only where those changed the take (within continuity_s). A long
    /// take where fragments are joined one after another in time needs a
    /// round per step: about 8 a minute on the benchmark takes.
    int max_rounds = 100000;
    /// Threads (OpenMP) for the swap check, the probes and the whole-span
    /// checks; 0: as many as the machine has. The result does not depend on it.
    int threads = 0;
};

/// A fragment joined to a marker.
struct LabelAssignment {
    std::string fragment;
    std::string marker;
    std::size_t first = 0, last = 0;  ///< frames (inclusive)
    std::size_t samples = 0;
    double mean_distance = 0.0;  ///< to the marker's estimate, take units
    /// The labeler chooses, for a fragment, among the markers it was judged
    /// against (mean distance to each one's estimate over the fragment's
    /// span): the next best of those, and how much farther its estimate was
    /// (second mean distance - mean_distance, take units; the judge's latest
    /// verdict per marker counts). Negative where a nearer marker was turned
    /// down (it drifted from its estimate, or was captured in the fragment's
    /// frames). "" and NaN when no other marker was judged for this fragment.
    std::string second_marker;
    double margin = 0.0;
};

/// A fragment left unlabeled, and why.
struct LabelRejection {
    std::string fragment;
    std::size_t first = 0, last = 0, samples = 0;
    std::string reason;
    std::string nearest_marker;          ///< the best candidate tried ("" if none)
    double nearest_mean_distance = 0.0;  ///< its mean distance (NaN if none)
};

/// A run of frames in which two labeled markers had swapped and were put back.
struct SwapFix {
    std::string marker_a, marker_b;
    std::size_t first = 0, last = 0;
};

struct LabelReport {
    std::string units;       ///< the take's units, those of every distance here
    double threshold = 0.0;  ///< take units
    std::size_t labeled_samples = 0;
    std::size_t rounds = 0;
    std::vector<LabelAssignment> assignments;
    std::vector<LabelRejection> rejections;
    std::vector<SwapFix> swaps;
    std::size_t swap_check_frames = 0;  ///< frames the swap check looked at (LabelOptions::swap_check_stride)
};

struct LabelResult {
    Take take;  ///< assigned fragments joined (kLabeled); the rest stay unlabeled
    LabelReport report;
};

/// Joins unlabeled fragments to the markers they belong to. `mesh` may be
/// null (built from the take's first complete frame).
LabelResult label(const Take& take, const MarkerMesh* mesh, const LabelOptions& options = {},
                  const ProgressFn& progress = {});

}  // namespace facecap_pcl
