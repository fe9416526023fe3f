// SPDX-License-Identifier: MIT
// facecap_pcl (private): text table helpers.
#include "detail/text_table.h"

#include <charconv>
#include <cmath>
#include <limits>

#include "facecap_pcl/errors.h"

namespace facecap_pcl {
namespace detail {

LineReader::LineReader(const std::string& path) : path_(path), buffer_(1 << 20) {
    in_.rdbuf()->pubsetbuf(buffer_.data(), static_cast<std::streamsize>(buffer_.size()));
    in_.open(path, std::ios::binary);
    if (!in_) throw IoError("cannot open '" + path + "' for reading");
}

bool LineReader::next(std::string_view& line) {
    if (replay_) {
        replay_ = false;
        line = line_;
        return true;
    }
    if (!std::getline(in_, line_)) {
        if (in_.bad()) throw IoError("read error in '" + path_ + "'");
        return false;
    }
    ++line_no_;
    if (!line_.empty() && line_.back() == '\r') line_.pop_back();
    if (line_no_ == 1 && line_.compare(0, 3, "\xEF\xBB\xBF") == 0) line_.erase(0, 3);
    if (line_.find('\0') != std::string::npos)
        fail("binary data (NUL byte) in a text file");
    line = line_;
    return true;
}

void LineReader::fail(const std::string& what) const {
    throw FormatError(path_ + ":" + std::to_string(line_no_) + ": " + what);
}

void split(std::string_view line, char sep, std::vector<std::string_view>& out) {
    out.clear();
    std::size_t start = 0;
    while (true) {
        const std::size_t end = line.find(sep, start);
        if (end == std::string_view::npos) {
            out.push_back(line.substr(start));
            return;
        }
        out.push_back(line.substr(start, end - start));
        start = end + 1;
    }
}

std::string_view trim(std::string_view s) {
    while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
    while (!s.empty() && (s.back() == ' ' || s.back() == '\t')) s.remove_suffix(1);
    return s;
}

namespace {

[[noreturn]] void bad_cell(const LineReader& reader, std::size_t column,
                           std::string_view column_name, std::string_view cell,
                           const char* what) {
    std::string text(cell.substr(0, 40));
    reader.fail("column " + std::to_string(column + 1) + " ('" +
                std::string(column_name) + "'): " + what + ": '" + text + "'");
}

}  // namespace

double parse_cell(std::string_view cell, const LineReader& reader,
                  std::size_t column, std::string_view column_name) {
    cell = trim(cell);
    if (cell.empty() || cell == "nan" || cell == "NaN" || cell == "NAN")
        return std::numeric_limits<double>::quiet_NaN();
    if (cell.front() == '+') cell.remove_prefix(1);
    double v = 0.0;
    const auto [ptr, ec] = std::from_chars(cell.data(), cell.data() + cell.size(), v);
    if (ec == std::errc::result_out_of_range)
        bad_cell(reader, column, column_name, cell, "number out of range");
    if (ec != std::errc() || ptr != cell.data() + cell.size())
        bad_cell(reader, column, column_name, cell, "not a number");
    if (!std::isfinite(v)) bad_cell(reader, column, column_name, cell, "not a finite number");
    return v;
}

long parse_integer(std::string_view cell, const LineReader& reader,
                   std::size_t column, std::string_view column_name) {
    cell = trim(cell);
    long v = 0;
    const auto [ptr, ec] = std::from_chars(cell.data(), cell.data() + cell.size(), v);
    if (cell.empty() || ec != std::errc() || ptr != cell.data() + cell.size())
        bad_cell(reader, column, column_name, cell, "not an integer");
    return v;
}

void append_number(std::string& out, double v) {
    if (std::isnan(v)) return;
    char buf[32];
    const auto [ptr, ec] = std::to_chars(buf, buf + sizeof(buf), v);
    (void)ec;  // 32 chars always hold a double's shortest form
    out.append(buf, ptr);
}

}  // namespace detail
}  // namespace facecap_pcl
