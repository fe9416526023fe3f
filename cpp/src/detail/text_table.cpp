// SPDX-License-Identifier: MIT
// facecap_pcl (private): text table helpers.
#include "detail/text_table.h"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <limits>

#include "facecap_pcl/errors.h"

namespace facecap_pcl {
namespace detail {

LineReader::LineReader(const std::string& path) : path_(path), buffer_(1 << 20) {
    in_.rdbuf()->pubsetbuf(buffer_.data(), static_cast<std::streamsize>(buffer_.size()));
    in_.open(path, std::ios::binary);
    if (!in_) throw IoError("cannot open '" + path + "' for reading");
    char head[4] = {};
    in_.read(head, sizeof(head));
    const EncodingSniff sniff = sniff_encoding(std::string_view(head, static_cast<std::size_t>(in_.gcount())));
    in_.clear();
    in_.seekg(static_cast<std::streamoff>(sniff.bom_bytes));
    if (!in_) throw IoError("read error in '" + path_ + "'");
    encoding_ = sniff.encoding;
    next_offset_ = sniff.bom_bytes;
}

bool LineReader::read_raw_line() {
    raw_.clear();
    line_offset_ = next_offset_;
    if (encoding_ == TextEncoding::kUtf8) {
        if (!std::getline(in_, raw_)) {
            if (in_.bad()) throw IoError("read error in '" + path_ + "'");
            return false;
        }
        next_offset_ += raw_.size() + (in_.eof() ? 0 : 1);
        return true;
    }
    // UTF-16: code units up to the LF unit (0x000A, two bytes).
    std::streambuf* sb = in_.rdbuf();
    const bool big = encoding_ == TextEncoding::kUtf16Be;
    bool any = false;
    while (true) {
        const int a = sb->sbumpc();
        if (a == std::char_traits<char>::eof()) break;
        any = true;
        ++next_offset_;
        const int b = sb->sbumpc();
        if (b == std::char_traits<char>::eof()) {
            raw_ += static_cast<char>(a);  // a dangling odd byte: decode says so
            break;
        }
        ++next_offset_;
        if ((big ? (a << 8) | b : (b << 8) | a) == '\n') break;
        raw_ += static_cast<char>(a);
        raw_ += static_cast<char>(b);
    }
    return any;
}

void LineReader::fail_at_byte(std::size_t offset_in_line, unsigned byte, const std::string& why) const {
    char hex[8];
    std::snprintf(hex, sizeof(hex), "0x%02X", byte & 0xFFFFu);
    fail("byte " + std::string(hex) + " at byte offset " + std::to_string(line_offset_ + offset_in_line) + " (column " +
         std::to_string(offset_in_line + 1) + " of the line) " + why);
}

void LineReader::decode_utf8_line() {
    if (!raw_.empty() && raw_.back() == '\r') raw_.pop_back();
    const std::size_t control = find_non_text_byte(raw_, false);
    if (control != std::string::npos)
        fail_at_byte(control, static_cast<unsigned char>(raw_[control]),
                     "is a control character, text in no encoding (binary data in a text file?)");
    if (is_valid_utf8(raw_)) {
        line_.swap(raw_);
        return;
    }
    // Windows tools in many labs write names in their code page.
    const std::size_t undefined = find_non_text_byte(raw_, true);
    if (undefined != std::string::npos)
        fail_at_byte(undefined, static_cast<unsigned char>(raw_[undefined]),
                     "fits no encoding: the line is not UTF-8, and Windows-1252 defines no such byte");
    if (warnings_.empty())
        warnings_.push_back("the file is not UTF-8 (line " + std::to_string(line_no_) +
                            " first): its text was read as Windows-1252 (Latin-1), as Windows "
                            "tools write it; check the names with accents");
    line_ = windows_1252_to_utf8(raw_);
}

void LineReader::decode_utf16_line() {
    const bool big = encoding_ == TextEncoding::kUtf16Be;
    const std::size_t bad = utf16_to_utf8(raw_, big, line_);
    if (bad != std::string::npos)
        fail_at_byte(bad, static_cast<unsigned char>(raw_[bad]),
                     "fits no encoding: the file is UTF-16 and this is an unpaired surrogate "
                     "or a lone last byte");
    if (!line_.empty() && line_.back() == '\r') line_.pop_back();
    for (std::size_t i = 0; i + 1 < raw_.size(); i += 2) {
        const unsigned u = big ? (static_cast<unsigned char>(raw_[i]) << 8) | static_cast<unsigned char>(raw_[i + 1])
                               : (static_cast<unsigned char>(raw_[i + 1]) << 8) | static_cast<unsigned char>(raw_[i]);
        const bool last_cr = u == '\r' && i + 2 == raw_.size();
        if (((u < 0x20 && u != '\t') || u == 0x7F) && !last_cr)
            fail_at_byte(i, u, "(a UTF-16 code unit) is a control character, text in no encoding");
    }
}

bool LineReader::next(std::string_view& line) {
    if (replay_) {
        replay_ = false;
        line = line_;
        return true;
    }
    if (!read_raw_line()) return false;
    ++line_no_;
    if (encoding_ == TextEncoding::kUtf8)
        decode_utf8_line();
    else
        decode_utf16_line();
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

[[noreturn]] void bad_cell(const LineReader& reader, std::size_t column, std::string_view column_name,
                           std::string_view cell, const char* what) {
    std::string text(utf8_prefix(cell, 40));
    reader.fail("column " + std::to_string(column + 1) + " ('" + std::string(column_name) + "'): " + what + ": '" +
                text + "'");
}

}  // namespace

double parse_cell(std::string_view cell, const LineReader& reader, std::size_t column, std::string_view column_name) {
    cell = trim(cell);
    if (cell.empty() || cell == "nan" || cell == "NaN" || cell == "NAN")
        return std::numeric_limits<double>::quiet_NaN();
    if (cell.front() == '+') cell.remove_prefix(1);
    double v = 0.0;
    const auto [ptr, ec] = std::from_chars(cell.data(), cell.data() + cell.size(), v);
    if (ec == std::errc::result_out_of_range) bad_cell(reader, column, column_name, cell, "number out of range");
    if (ec != std::errc() || ptr != cell.data() + cell.size())
        bad_cell(reader, column, column_name, cell, "not a number");
    if (!std::isfinite(v)) bad_cell(reader, column, column_name, cell, "not a finite number");
    return v;
}

long parse_integer(std::string_view cell, const LineReader& reader, std::size_t column, std::string_view column_name) {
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
