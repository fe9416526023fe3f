// SPDX-License-Identifier: MIT
// facecap_pcl: the cleaning pipeline.
#include "facecap_pcl/pipeline.h"

#include <algorithm>
#include <cstdio>
#include <string>
#include <utility>

#include "detail/denoising.h"
#include "detail/gap_filling.h"
#include "detail/labeling.h"

namespace facecap_pcl {

CleanOptions CleanOptions::fast() {
    CleanOptions o;
    o.label_options.fix_swaps = false;
    o.fill_options.method = "local_neutral";
    o.denoise_options.iterations = 1;
    o.denoise_options.reject_spikes = false;
    return o;
}

std::string face_likeness_warning(const MarkerMesh& mesh, const std::string& units) {
    // Face marker sets seen: 17 to 110 markers, mean edges of 8 to 30 mm, a
    // face about 150 to 250 mm across. A body set has edges of 100 mm and more.
    constexpr double kMaxFaceEdgeMm = 60.0, kMinFaceEdgeMm = 2.0, kMaxFaceExtentMm = 400.0;
    constexpr std::size_t kMaxFaceMarkers = 400;
    const double mm = millimetres_per_unit(units);
    const double edge = mesh.mean_edge_length() * mm;
    const RowMatrixX3d& ref = mesh.reference();
    const double extent = ref.rows() ? (ref.colwise().maxCoeff() - ref.colwise().minCoeff()).norm() * mm : 0.0;
    char buf[256];
    if (edge > kMaxFaceEdgeMm || edge < kMinFaceEdgeMm || extent > kMaxFaceExtentMm ||
        mesh.num_markers() > kMaxFaceMarkers) {
        std::snprintf(buf, sizeof buf,
                      "the markers do not look like a face: %zu markers, a mean mesh edge of %.1f mm and an extent "
                      "of %.0f mm (a face: 17 to 400 markers, edges of 2 to 60 mm, at most 400 mm across); the "
                      "stages still run, and change only what they can check",
                      mesh.num_markers(), edge, extent);
        return buf;
    }
    return "";
}

namespace {

// The take's markers less those the mesh leaves out (drop_unseen).
Take without_left_out(const Take& take, const MarkerMesh& mesh) {
    std::vector<std::string> kept;
    for (const std::string& name : take.names())
        if (std::none_of(mesh.left_out().begin(), mesh.left_out().end(),
                         [&](const LeftOutMarker& l) { return l.name == name; }))
            kept.push_back(name);
    return take.select_markers(kept);
}

// The stages on `take` (checked) with `mesh`.
CleanResult clean_with(const Take& take, MarkerMesh mesh, const CleanOptions& options, const ProgressFn& progress) {
    // With labeling on, the labeling's output is the first copy of the take
    // (the fragments it takes are not copied twice).
    CleanResult result{options.label ? Take() : take, std::move(mesh), {}};
    CleanReport& rep = result.report;
    rep.left_out = result.mesh.left_out();
    rep.warnings = take.warnings();
    if (std::string w = face_likeness_warning(result.mesh, take.units()); !w.empty())
        rep.warnings.push_back(std::move(w));
    rep.units = take.units();
    rep.frames = take.num_frames();
    rep.markers = take.num_markers();
    rep.missing_before = take.num_frames() * take.num_markers() - take.count_present();
    if (options.label) {
        LabelOptions lo = options.label_options;
        if (options.threads > 0) lo.threads = options.threads;
        LabelResult r = detail::label_unchecked(take, &result.mesh, lo, progress);
        result.take = std::move(r.take);
        rep.label = std::move(r.report);
        rep.labeled = true;
    }
    if (options.fill) {
        GapFillOptions fo = options.fill_options;
        if (options.threads > 0) fo.threads = options.threads;
        GapFillResult r = detail::fill_gaps_unchecked(std::move(result.take), &result.mesh, fo, progress);
        result.take = std::move(r.take);
        rep.fill = std::move(r.report);
        rep.filled = true;
    }
    if (options.denoise) {
        DenoiseOptions dn = options.denoise_options;
        if (options.threads > 0) dn.threads = options.threads;
        DenoiseResult r = detail::denoise_unchecked(std::move(result.take), &result.mesh, dn, progress);
        result.take = std::move(r.take);
        rep.denoise = std::move(r.report);
        rep.denoised = true;
    }
    rep.missing_after = take.num_frames() * take.num_markers() - result.take.count_present();
    return result;
}

}  // namespace

CleanResult clean(const Take& take, const MarkerMesh* mesh, const CleanOptions& options, const ProgressFn& progress) {
    // Once, for every stage: each sample a later stage sees comes from this
    // input (a fragment's, a fill's or a smoothing's), so the stages' own
    // scans of the whole take (each a pass over its memory) are left out
    // (detail::label_unchecked, fill_gaps_unchecked, denoise_unchecked).
    check_coordinates(take, "clean");
    MarkerMesh used = mesh ? *mesh : MarkerMesh::from_take(take, options.reference_frame, options.mesh_options);
    if (options.drop_unseen && !used.left_out().empty()) {
        const Take kept = without_left_out(take, used);
        return clean_with(kept, std::move(used), options, progress);
    }
    return clean_with(take, std::move(used), options, progress);
}

}  // namespace facecap_pcl
