// SPDX-License-Identifier: MIT
// facecap_pcl: Take storage, validation and unit conversion.
#include "facecap_pcl/take.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <iomanip>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <tuple>
#include <unordered_set>
#include <utility>

#include "detail/gaps.h"
#include "detail/memory.h"
#include "detail/text_encoding.h"

namespace facecap_pcl {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

void check_names(const std::vector<std::string>& names, const char* what) {
    std::unordered_set<std::string> seen;
    for (std::size_t i = 0; i < names.size(); ++i) {
        if (names[i].empty() && std::string(what) == "marker")
            throw std::invalid_argument("marker " + std::to_string(i) + " has an empty name");
        if (names[i][0] == '*' && std::string(what) == "marker")
            throw std::invalid_argument("marker name '" + names[i] +
                                        "' starts with '*', which marks an unlabeled "
                                        "fragment in every take file; rename it");
        if (!names[i].empty() && !seen.insert(names[i]).second)
            throw std::invalid_argument("duplicate " + std::string(what) + " name '" + names[i] + "'");
    }
}

}  // namespace

std::string normalize_units(const std::string& units) {
    std::string word;
    for (char c : units) {
        if (std::isspace(static_cast<unsigned char>(c)) || c == '(') {
            if (word.empty()) continue;
            break;
        }
        word += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    }
    if (word == "mm" || word == "millimeter" || word == "millimeters" || word == "millimetre" || word == "millimetres")
        return "mm";
    if (word == "cm" || word == "centimeter" || word == "centimeters" || word == "centimetre" || word == "centimetres")
        return "cm";
    if (word == "m" || word == "meter" || word == "meters" || word == "metre" || word == "metres") return "m";
    throw std::invalid_argument("unknown units '" + units + "' (expected mm, cm or m)");
}

double millimetres_per_unit(const std::string& units) {
    const std::string u = normalize_units(units);
    if (u == "mm") return 1.0;
    if (u == "cm") return 10.0;
    return 1000.0;
}

Take::Take(std::size_t frames, std::vector<std::string> names, double rate, const std::string& units, long first_frame)
    : frames_(frames), names_(std::move(names)), units_(normalize_units(units)), first_frame_(first_frame) {
    check_names(names_, "marker");
    set_rate(rate);
    detail::assign_prefaulted(positions_, frames_ * names_.size() * 3, kNaN);
    detail::assign_prefaulted(flags_, frames_ * names_.size(), std::uint8_t{0});
}

void Take::set_rate(double rate) {
    if (!(rate > 0.0) || !std::isfinite(rate))
        throw std::invalid_argument("frame rate must be positive and finite, got " + std::to_string(rate));
    rate_ = rate;
}

void Take::set_units(const std::string& units) { units_ = normalize_units(units); }

void Take::set_residual_scale(double scale) {
    if (!(scale >= 0.0) || !std::isfinite(scale))
        throw std::invalid_argument("residual scale must be 0 (unknown) or positive and finite, got " +
                                    std::to_string(scale));
    residual_scale_ = scale;
}

void Take::rename_marker(std::size_t marker, const std::string& name) {
    if (marker >= names_.size()) throw std::out_of_range("no marker " + std::to_string(marker));
    std::vector<std::string> renamed = names_;
    renamed[marker] = name;
    check_names(renamed, "marker");
    names_ = std::move(renamed);
}

std::size_t Take::marker_index(const std::string& name) const {
    auto it = std::find(names_.begin(), names_.end(), name);
    if (it == names_.end()) throw std::invalid_argument("unknown marker '" + name + "'");
    return static_cast<std::size_t>(it - names_.begin());
}

bool Take::has_marker(const std::string& name) const {
    return std::find(names_.begin(), names_.end(), name) != names_.end();
}

Eigen::Map<RowMatrixX3d> Take::frame(std::size_t f) {
    if (f >= frames_) throw std::out_of_range("no frame " + std::to_string(f));
    return Eigen::Map<RowMatrixX3d>(&positions_[f * num_markers() * 3], static_cast<Eigen::Index>(num_markers()), 3);
}

Eigen::Map<const RowMatrixX3d> Take::frame(std::size_t f) const {
    if (f >= frames_) throw std::out_of_range("no frame " + std::to_string(f));
    return Eigen::Map<const RowMatrixX3d>(&positions_[f * num_markers() * 3], static_cast<Eigen::Index>(num_markers()),
                                          3);
}

std::size_t Take::count_present() const {
    std::size_t n = 0;
    for (std::size_t f = 0; f < frames_; ++f)
        for (std::size_t m = 0; m < num_markers(); ++m) n += present(f, m);
    return n;
}

void Take::mark_present_as_captured() {
    for (std::size_t f = 0; f < frames_; ++f)
        for (std::size_t m = 0; m < num_markers(); ++m) {
            std::uint8_t& fl = flags_[f * num_markers() + m];
            if (present(f, m) && fl == 0) fl = kCaptured;
        }
}

namespace {

bool finite_xyz(const double* p) { return std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]); }

// `xyz` (#length by 3, from frame `first`) trimmed to its present samples:
// its first frame and samples (none when nothing is present).
std::pair<std::size_t, std::vector<double>> trimmed(std::size_t first, std::vector<double> xyz) {
    const std::size_t length = xyz.size() / 3;
    std::size_t lo = 0, hi = length;
    while (lo < hi && !finite_xyz(&xyz[3 * lo])) ++lo;
    while (hi > lo && !finite_xyz(&xyz[3 * (hi - 1)])) --hi;
    if (hi == lo) return {0, {}};
    if (lo > 0 || hi < length) xyz = std::vector<double>(xyz.begin() + 3 * lo, xyz.begin() + 3 * hi);
    xyz.shrink_to_fit();
    return {first + lo, std::move(xyz)};
}

}  // namespace

std::size_t Take::add_unlabeled(const std::string& name) { return add_unlabeled(name, 0, {}); }

std::size_t Take::add_unlabeled(const std::string& name, std::size_t first, std::vector<double> xyz) {
    if (xyz.size() % 3 != 0)
        throw std::invalid_argument("unlabeled fragment '" + name + "' has " + std::to_string(xyz.size()) +
                                    " values, not a multiple of 3 (length x 3)");
    const std::size_t length = xyz.size() / 3;
    if (length > 0 && (first >= frames_ || length > frames_ - first))
        throw std::invalid_argument("unlabeled fragment '" + name + "' spans frames " + std::to_string(first) + " to " +
                                    std::to_string(first + length - 1) + ", past the take's " +
                                    std::to_string(frames_) + " frames");
    // One name against the others: a reader adds thousands of fragments.
    if (!name.empty() && std::find(unlabeled_names_.begin(), unlabeled_names_.end(), name) != unlabeled_names_.end())
        throw std::invalid_argument("duplicate unlabeled name '" + name + "'");
    Fragment fr;
    std::tie(fr.first, fr.xyz) = trimmed(first, std::move(xyz));
    unlabeled_.push_back(std::move(fr));
    unlabeled_names_.push_back(name);
    return unlabeled_names_.size() - 1;
}

void Take::set_unlabeled(const std::vector<double>& data, std::vector<std::string> names) {
    const std::size_t nu = names.size();
    if (data.size() != frames_ * nu * 3)
        throw std::invalid_argument("unlabeled data has " + std::to_string(data.size()) +
                                    " values, expected frames x fragments x 3 = " + std::to_string(frames_ * nu * 3));
    check_names(names, "unlabeled");
    std::vector<Fragment> frags(nu);
    std::vector<double> column(frames_ * 3);
    for (std::size_t u = 0; u < nu; ++u) {
        for (std::size_t f = 0; f < frames_; ++f) std::copy_n(&data[(f * nu + u) * 3], 3, &column[3 * f]);
        std::tie(frags[u].first, frags[u].xyz) = trimmed(0, column);
    }
    unlabeled_ = std::move(frags);
    unlabeled_names_ = std::move(names);
}

std::vector<double> Take::unlabeled_dense() const {
    const std::size_t nu = num_unlabeled();
    std::vector<double> out(frames_ * nu * 3, kNaN);
    for (std::size_t u = 0; u < nu; ++u) {
        const Fragment& fr = unlabeled_[u];
        for (std::size_t k = 0; k < fr.xyz.size() / 3; ++k)
            std::copy_n(&fr.xyz[3 * k], 3, &out[((fr.first + k) * nu + u) * 3]);
    }
    return out;
}

Take::Span Take::unlabeled_span(std::size_t u) const {
    const Fragment& fr = unlabeled_.at(u);
    return Span{fr.first, fr.xyz.size() / 3, fr.xyz.data()};
}

Eigen::Vector3d Take::unlabeled_at(std::size_t f, std::size_t u) const {
    const Fragment& fr = unlabeled_[u];
    if (f < fr.first || f >= fr.first + fr.xyz.size() / 3) return Eigen::Vector3d::Constant(kNaN);
    return Eigen::Map<const Eigen::Vector3d>(&fr.xyz[3 * (f - fr.first)]);
}

bool Take::unlabeled_present(std::size_t f, std::size_t u) const {
    const Fragment& fr = unlabeled_[u];
    return f >= fr.first && f < fr.first + fr.xyz.size() / 3 && finite_xyz(&fr.xyz[3 * (f - fr.first)]);
}

void Take::set_unlabeled_at(std::size_t f, std::size_t u, const Eigen::Vector3d& xyz) {
    if (f >= frames_) throw std::out_of_range("no frame " + std::to_string(f));
    Fragment& fr = unlabeled_.at(u);
    const std::size_t length = fr.xyz.size() / 3;
    if (length == 0) {
        fr.first = f;
        fr.xyz.assign(3, kNaN);
    } else if (f < fr.first) {
        fr.xyz.insert(fr.xyz.begin(), 3 * (fr.first - f), kNaN);
        fr.first = f;
    } else if (f >= fr.first + length) {
        fr.xyz.resize(3 * (f - fr.first + 1), kNaN);
    }
    Eigen::Map<Eigen::Vector3d>(&fr.xyz[3 * (f - fr.first)]) = xyz;
}

std::size_t Take::unlabeled_samples() const {
    std::size_t n = 0;
    for (const Fragment& fr : unlabeled_) n += fr.xyz.size() / 3;
    return n;
}

Take Take::with_metadata(std::size_t frames, std::vector<std::string> names, long first_frame) const {
    Take out;
    out.frames_ = frames;
    out.names_ = std::move(names);
    out.rate_ = rate_;
    out.units_ = units_;
    out.first_frame_ = first_frame;
    out.residual_scale_ = residual_scale_;
    out.source_path_ = source_path_;  // a part of a file is still that file: writers refuse it
    out.warnings_ = warnings_;
    return out;
}

void Take::add_warning(const std::string& warning) { warnings_.push_back(detail::to_utf8_name(warning)); }

Take Take::without_unlabeled() const {
    Take out = with_metadata(frames_, names_, first_frame_);
    detail::copy_prefaulted(out.positions_, positions_);
    detail::copy_prefaulted(out.flags_, flags_);
    detail::copy_prefaulted(out.residuals_, residuals_);
    detail::copy_prefaulted(out.camera_masks_, camera_masks_);
    return out;
}

namespace {

// Rows [first, last) of `src`, a buffer of rows of `width` values, into `dst`.
template <class T>
void copy_rows(std::vector<T>& dst, const std::vector<T>& src, std::size_t first, std::size_t last, std::size_t width) {
    detail::reserve_prefaulted(dst, (last - first) * width);
    dst.assign(src.begin() + static_cast<std::ptrdiff_t>(first * width),
               src.begin() + static_cast<std::ptrdiff_t>(last * width));
}

// Columns `columns` of `src`, #rows by #width (each cell `cell` values),
// into `dst`: #rows by #columns.size() cells.
template <class T>
void copy_columns(std::vector<T>& dst, const std::vector<T>& src, std::size_t rows, std::size_t width,
                  const std::vector<std::size_t>& columns, std::size_t cell) {
    detail::reserve_prefaulted(dst, rows * columns.size() * cell);
    dst.clear();
    for (std::size_t r = 0; r < rows; ++r)
        for (std::size_t c : columns) {
            const auto at = src.begin() + static_cast<std::ptrdiff_t>((r * width + c) * cell);
            dst.insert(dst.end(), at, at + static_cast<std::ptrdiff_t>(cell));
        }
}

}  // namespace

Take Take::slice_frames(std::size_t first, std::size_t last) const {
    if (first > last || last > frames_)
        throw std::out_of_range("frames " + std::to_string(first) + " to " + std::to_string(last) +
                                " (end excluded) are not a range of the take's " + std::to_string(frames_) + " frames");
    const std::size_t nm = num_markers();
    Take out = with_metadata(last - first, names_, first_frame_ + static_cast<long>(first));
    copy_rows(out.positions_, positions_, first, last, nm * 3);
    copy_rows(out.flags_, flags_, first, last, nm);
    if (has_residuals()) copy_rows(out.residuals_, residuals_, first, last, nm);
    if (has_camera_masks()) copy_rows(out.camera_masks_, camera_masks_, first, last, nm);
    for (std::size_t u = 0; u < num_unlabeled(); ++u) {
        const Fragment& fr = unlabeled_[u];
        const std::size_t lo = std::max(first, fr.first), hi = std::min(last, fr.first + fr.xyz.size() / 3);
        if (lo >= hi) continue;
        Fragment cut;
        std::tie(cut.first, cut.xyz) = trimmed(
                lo - first, std::vector<double>(fr.xyz.begin() + static_cast<std::ptrdiff_t>(3 * (lo - fr.first)),
                                                fr.xyz.begin() + static_cast<std::ptrdiff_t>(3 * (hi - fr.first))));
        if (cut.xyz.empty()) continue;  // only missing samples in the range
        out.unlabeled_.push_back(std::move(cut));
        out.unlabeled_names_.push_back(unlabeled_names_[u]);
    }
    return out;
}

Take Take::select_markers(const std::vector<std::string>& names) const {
    check_names(names, "marker");
    std::vector<std::size_t> columns;
    columns.reserve(names.size());
    for (const std::string& name : names) columns.push_back(marker_index(name));
    Take out = with_metadata(frames_, names, first_frame_);
    copy_columns(out.positions_, positions_, frames_, num_markers(), columns, 3);
    copy_columns(out.flags_, flags_, frames_, num_markers(), columns, 1);
    if (has_residuals()) copy_columns(out.residuals_, residuals_, frames_, num_markers(), columns, 1);
    if (has_camera_masks()) copy_columns(out.camera_masks_, camera_masks_, frames_, num_markers(), columns, 1);
    out.unlabeled_names_ = unlabeled_names_;
    out.unlabeled_ = unlabeled_;
    return out;
}

Take Take::to_units(const std::string& units) const {
    const std::string target = normalize_units(units);
    Take out = *this;
    const double s = millimetres_per_unit(units_) / millimetres_per_unit(target);
    if (s != 1.0) {
        for (double& v : out.positions_) v *= s;
        for (Fragment& fr : out.unlabeled_)
            for (double& v : fr.xyz) v *= s;
        for (double& r : out.residuals_)
            if (r >= 0.0) r *= s;  // -1 marks a gap in any units
        out.residual_scale_ *= s;
    }
    out.units_ = target;
    return out;
}

namespace {

std::string number(double v) {
    std::ostringstream s;
    s << std::setprecision(10) << v;
    return s.str();
}

// The first present point of `xyz` (#count by 3) with a coordinate beyond
// `limit`, or count. Blocks of points are screened first with no branch on
// the values (NaN is never beyond the limit, so a block of missing and
// in-range samples passes in vector operations); only a block with a value
// beyond it (or an infinity, which marks its point missing) is looked at
// point by point.
std::size_t first_out_of_range(const double* xyz, std::size_t count, double limit, double* value) {
    constexpr std::size_t kBlock = 256;
    for (std::size_t start = 0; start < count; start += kBlock) {
        const std::size_t end = std::min(count, start + kBlock);
        bool beyond = false;
        for (std::size_t k = 3 * start; k < 3 * end; ++k) beyond |= std::abs(xyz[k]) > limit;
        if (!beyond) continue;
        for (std::size_t i = start; i < end; ++i) {
            const double* p = xyz + 3 * i;
            if (!(std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]))) continue;
            for (int c = 0; c < 3; ++c)
                if (std::abs(p[c]) > limit) {
                    *value = p[c];
                    return i;
                }
        }
    }
    return count;
}

[[noreturn]] void out_of_range(const std::string& what, const std::string& point, const std::string& where,
                               double value, const std::string& units) {
    throw std::invalid_argument(what + ": " + point + where + " has coordinate " + number(value) + " " + units +
                                ", beyond the +-" + number(kMaxCoordinateMm / millimetres_per_unit(units)) + " " +
                                units +
                                " (1000 km) a capture can hold: a corrupt sample; set it to "
                                "NaN to mark it missing");
}

}  // namespace

void check_coordinates(const Take& take, const std::string& what) {
    const double limit = kMaxCoordinateMm / millimetres_per_unit(take.units());
    const std::size_t nm = take.num_markers(), nu = take.num_unlabeled();
    double v = 0.0;
    // The first frame with a fragment sample out of range; at that frame and
    // before, markers are checked first, as a frame-by-frame scan would.
    std::size_t bad_u = nu, bad_f = take.num_frames();
    double bad_v = 0.0;
    for (std::size_t u = 0; u < nu; ++u) {
        const Take::Span sp = take.unlabeled_span(u);
        const std::size_t k = first_out_of_range(sp.xyz, sp.length, limit, &v);
        if (k < sp.length && sp.first + k < bad_f) bad_u = u, bad_f = sp.first + k, bad_v = v;
    }
    // The labeled samples of frames [0, bad_f] in one scan, frame after frame.
    const std::size_t frames = std::min(take.num_frames(), bad_f + 1), points = frames * nm;
    const std::size_t k = first_out_of_range(take.positions_data(), points, limit, &v);
    if (k < points)
        out_of_range(what, "marker '" + take.names()[k % nm] + "'", " at frame " + std::to_string(k / nm), v,
                     take.units());
    if (bad_u < nu)
        out_of_range(what, "unlabeled fragment '" + take.unlabeled_names()[bad_u] + "'",
                     " at frame " + std::to_string(bad_f), bad_v, take.units());
}

void check_coordinates(const double* xyz, std::size_t count, const std::string& units,
                       const std::vector<std::string>& names, const std::string& what) {
    double v = 0.0;
    const std::size_t i = first_out_of_range(xyz, count, kMaxCoordinateMm / millimetres_per_unit(units), &v);
    if (i < count)
        out_of_range(what, i < names.size() ? "marker '" + names[i] + "'" : "point " + std::to_string(i), "", v, units);
}

namespace {

// The gap of `marker` over frames [first, end) of a take of `frames` frames.
Gap make_gap(std::size_t marker, std::size_t first, std::size_t end, std::size_t frames) {
    Gap gap;
    gap.marker = marker;
    gap.first = first;
    gap.length = end - first;
    gap.interior = first > 0 && end < frames;
    return gap;
}

}  // namespace

std::vector<Gap> find_gaps(const Take& take, std::size_t marker) {
    if (marker >= take.num_markers()) throw std::out_of_range("no marker " + std::to_string(marker));
    std::vector<Gap> gaps;
    const std::size_t n = take.num_frames();
    std::size_t f = 0;
    while (f < n) {
        if (take.present(f, marker)) {
            ++f;
            continue;
        }
        std::size_t g = f;
        while (g < n && !take.present(g, marker)) ++g;
        gaps.push_back(make_gap(marker, f, g, n));
        f = g;
    }
    return gaps;
}

namespace {

// The gaps of a take of n frames and nm markers where present(f, m) is
// false. Frame by frame, in memory order (a scan per marker would stride
// across every frame once per marker), each marker's open gap closed where
// it comes back; returned by marker, then frame, as find_gaps(take, m) does.
template <class Present>
std::vector<Gap> find_gaps_where(std::size_t n, std::size_t nm, Present present) {
    constexpr std::size_t kNone = static_cast<std::size_t>(-1);
    std::vector<std::vector<Gap>> per(nm);
    std::vector<std::size_t> open(nm, kNone);
    auto close = [&](std::size_t m, std::size_t end) {
        per[m].push_back(make_gap(m, open[m], end, n));
        open[m] = kNone;
    };
    for (std::size_t f = 0; f < n; ++f)
        for (std::size_t m = 0; m < nm; ++m) {
            const bool here = present(f, m);
            if (!here && open[m] == kNone)
                open[m] = f;
            else if (here && open[m] != kNone)
                close(m, f);
        }
    std::size_t total = 0;
    for (std::size_t m = 0; m < nm; ++m) {
        if (open[m] != kNone) close(m, n);
        total += per[m].size();
    }
    std::vector<Gap> all;
    all.reserve(total);
    for (const std::vector<Gap>& g : per) all.insert(all.end(), g.begin(), g.end());
    return all;
}

}  // namespace

std::vector<Gap> find_gaps(const Take& take) {
    return find_gaps_where(take.num_frames(), take.num_markers(),
                           [&](std::size_t f, std::size_t m) { return take.present(f, m); });
}

std::vector<Gap> detail::find_gaps(const std::uint8_t* present, std::size_t frames, std::size_t markers) {
    return find_gaps_where(frames, markers,
                           [&](std::size_t f, std::size_t m) { return present[f * markers + m] != 0; });
}

}  // namespace facecap_pcl
