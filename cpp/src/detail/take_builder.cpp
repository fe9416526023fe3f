// SPDX-License-Identifier: MIT
// facecap_pcl (private): TakeBuilder.
#include "detail/take_builder.h"

#include <cmath>
#include <limits>
#include <stdexcept>
#include <unordered_map>

#include "detail/text_table.h"
#include "facecap_pcl/errors.h"

namespace facecap_pcl {
namespace detail {

TakeBuilder::TakeBuilder(std::vector<std::string> point_names, std::string path)
    : names_(std::move(point_names)), path_(std::move(path)) {
    std::unordered_map<std::string, std::size_t> seen;
    for (std::size_t i = 0; i < names_.size(); ++i) {
        if (names_[i].empty()) continue;
        auto [it, fresh] = seen.emplace(names_[i], i);
        if (!fresh)
            throw FormatError(path_ + ": duplicate marker name '" + names_[i] + "' (points " +
                              std::to_string(it->second + 1) + " and " + std::to_string(i + 1) + ")");
    }
}

void TakeBuilder::reserve(std::size_t frames) { data_.reserve(frames * names_.size() * 3); }

void TakeBuilder::add_frame(const double* xyz) { data_.insert(data_.end(), xyz, xyz + names_.size() * 3); }

void TakeBuilder::add_flags(const std::uint8_t* flags) { flags_.insert(flags_.end(), flags, flags + names_.size()); }

void TakeBuilder::add_residuals(const double* residuals) {
    residuals_.insert(residuals_.end(), residuals, residuals + names_.size());
}

void TakeBuilder::add_camera_masks(const std::uint8_t* masks) {
    camera_masks_.insert(camera_masks_.end(), masks, masks + names_.size());
}

std::size_t TakeBuilder::num_frames() const { return names_.empty() ? 0 : data_.size() / (names_.size() * 3); }

void FragmentCollector::add(std::size_t f, std::size_t j, const double* xyz) {
    if (!(std::isfinite(xyz[0]) && std::isfinite(xyz[1]) && std::isfinite(xyz[2]))) return;
    Column& c = cols_[j];
    if (c.xyz.empty())
        c.first = f;
    else
        c.xyz.resize(3 * (f - c.first), std::numeric_limits<double>::quiet_NaN());  // the missing frames between
    c.xyz.insert(c.xyz.end(), xyz, xyz + 3);
}

void FragmentCollector::finish(Take& take, const std::vector<std::string>& names) {
    for (std::size_t j = 0; j < cols_.size(); ++j) {
        take.add_unlabeled(names[j], cols_[j].first, std::move(cols_[j].xyz));
        cols_[j] = Column{};
    }
}

Take TakeBuilder::build(double rate, const std::string& units, long first_frame) {
    const std::size_t frames = num_frames();
    std::vector<std::size_t> labeled, unlabeled;
    std::vector<std::string> labeled_names, unlabeled_names;
    for (std::size_t i = 0; i < names_.size(); ++i) {
        if (names_[i].empty() || is_unlabeled_name(names_[i])) {
            unlabeled.push_back(i);
            unlabeled_names.push_back(names_[i]);
        } else {
            labeled.push_back(i);
            labeled_names.push_back(names_[i]);
        }
    }
    Take take;
    try {
        take = Take(frames, labeled_names, rate, units, first_frame);
    } catch (const std::invalid_argument& e) {
        throw FormatError(path_ + ": " + e.what());
    }
    const std::size_t p = names_.size(), m = labeled.size(), u = unlabeled.size();
    const bool has_flags = flags_.size() == frames * p && frames > 0;
    const bool has_res = residuals_.size() == frames * p && frames > 0;
    const bool has_masks = camera_masks_.size() == frames * p && frames > 0;
    if (has_res) take.residuals().assign(frames * m, 0.0);
    if (has_masks) take.camera_masks().assign(frames * m, 0);
    FragmentCollector frag(u);
    for (std::size_t f = 0; f < frames; ++f) {
        const double* row = &data_[f * p * 3];
        for (std::size_t j = 0; j < m; ++j) {
            for (int c = 0; c < 3; ++c) take.positions()[(f * m + j) * 3 + c] = row[labeled[j] * 3 + c];
            if (has_flags) take.flags()[f * m + j] = flags_[f * p + labeled[j]];
            if (has_res) take.residuals()[f * m + j] = residuals_[f * p + labeled[j]];
            if (has_masks) take.camera_masks()[f * m + j] = camera_masks_[f * p + labeled[j]];
        }
        for (std::size_t j = 0; j < u; ++j) frag.add(f, j, row + unlabeled[j] * 3);
    }
    if (!has_flags) take.mark_present_as_captured();
    // Flags must agree with presence: a missing sample carries no flag.
    for (std::size_t f = 0; f < frames; ++f)
        for (std::size_t j = 0; j < m; ++j)
            if (!take.present(f, j)) take.flags()[f * m + j] = 0;
    try {
        frag.finish(take, unlabeled_names);
    } catch (const std::invalid_argument& e) {
        throw FormatError(path_ + ": " + e.what());
    }
    take.set_source_path(path_);
    data_.clear();
    data_.shrink_to_fit();
    return take;
}

}  // namespace detail
}  // namespace facecap_pcl
