// SPDX-License-Identifier: MIT
// facecap_pcl (private): line reading, splitting and strict number parsing for
// the text formats, with errors that name the file, line and column.
#pragma once

#include <cstdint>
#include <fstream>
#include <string>
#include <string_view>
#include <vector>

#include "detail/text_encoding.h"

namespace facecap_pcl {
namespace detail {

/// Reads a text file line by line, as UTF-8 whatever the file's encoding:
/// a UTF-8 BOM is skipped; UTF-16 (LE or BE, with a BOM or without one, see
/// sniff_encoding) is transcoded; a line that is not valid UTF-8 is read as
/// Windows-1252 (Latin-1) and warnings() says so. '\r' before '\n' is
/// stripped. Every line that next() returns is valid UTF-8, so every name a
/// reader takes from it is too.
class LineReader {
public:
    /// \throws IoError when the file cannot be opened.
    explicit LineReader(const std::string& path);

    /// Next line into `line` (valid until the next call); false at the end.
    /// \throws FormatError "<path>:<line>: ..." with the byte offset in the
    /// file for a byte that is text in no encoding: a NUL or other control
    /// byte (TAB aside) in any encoding, a byte Windows-1252 leaves undefined
    /// in a line that is not UTF-8, an unpaired UTF-16 surrogate.
    bool next(std::string_view& line);
    /// Puts the last line back, so that the next call returns it again.
    void unread() { replay_ = true; }
    std::size_t line_number() const { return line_no_; }
    const std::string& path() const { return path_; }
    TextEncoding encoding() const { return encoding_; }
    /// What the reader worked around (a file read as Windows-1252), one
    /// line each, for Take::add_warning.
    const std::vector<std::string>& warnings() const { return warnings_; }

    /// \throws FormatError "<path>:<line>: <what>".
    [[noreturn]] void fail(const std::string& what) const;

private:
    bool read_raw_line();  // the next line's bytes into raw_, without '\n'
    void decode_utf8_line();
    void decode_utf16_line();
    [[noreturn]] void fail_at_byte(std::size_t offset_in_line, unsigned byte, const std::string& why) const;

    std::string path_;
    std::ifstream in_;
    std::vector<char> buffer_;
    TextEncoding encoding_ = TextEncoding::kUtf8;
    std::string raw_;
    std::string line_;
    std::size_t line_no_ = 0;
    std::uintmax_t line_offset_ = 0;  // of raw_'s first byte in the file
    std::uintmax_t next_offset_ = 0;
    bool replay_ = false;
    std::vector<std::string> warnings_;
};

/// Splits on `sep` into `out` (cleared first); keeps empty fields.
void split(std::string_view line, char sep, std::vector<std::string_view>& out);

/// Trims ASCII spaces and tabs at both ends.
std::string_view trim(std::string_view s);

/// Parses one coordinate cell: empty, "nan" or "NaN" give NaN (missing);
/// otherwise the cell must be one finite decimal number.
/// \throws FormatError naming the file, line, column and the bad text.
double parse_cell(std::string_view cell, const LineReader& reader, std::size_t column, std::string_view column_name);

/// Parses an integer cell. \throws FormatError like parse_cell.
long parse_integer(std::string_view cell, const LineReader& reader, std::size_t column, std::string_view column_name);

/// Appends `v` in its shortest round-trip form ("" for NaN) to `out`.
void append_number(std::string& out, double v);

/// True when the name marks an unlabeled fragment (Vicon style "*12").
inline bool is_unlabeled_name(const std::string& name) { return !name.empty() && name[0] == '*'; }

}  // namespace detail
}  // namespace facecap_pcl
