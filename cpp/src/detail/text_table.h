// SPDX-License-Identifier: MIT
// facecap_pcl (private): line reading, splitting and strict number parsing for
// the text formats, with errors that name the file, line and column.
#pragma once

#include <fstream>
#include <string>
#include <string_view>
#include <vector>

namespace facecap_pcl {
namespace detail {

/// Reads a text file line by line; strips '\r' and a UTF-8 BOM on line 1.
class LineReader {
public:
    /// \throws IoError when the file cannot be opened.
    explicit LineReader(const std::string& path);

    /// Next line into `line` (valid until the next call); false at the end.
    bool next(std::string_view& line);
    /// Puts the last line back, so that the next call returns it again.
    void unread() { replay_ = true; }
    std::size_t line_number() const { return line_no_; }
    const std::string& path() const { return path_; }

    /// \throws FormatError "<path>:<line>: <what>".
    [[noreturn]] void fail(const std::string& what) const;

private:
    std::string path_;
    std::ifstream in_;
    std::vector<char> buffer_;
    std::string line_;
    std::size_t line_no_ = 0;
    bool replay_ = false;
};

/// Splits on `sep` into `out` (cleared first); keeps empty fields.
void split(std::string_view line, char sep, std::vector<std::string_view>& out);

/// Trims ASCII spaces and tabs at both ends.
std::string_view trim(std::string_view s);

/// Parses one coordinate cell: empty, "nan" or "NaN" give NaN (missing);
/// otherwise the cell must be one finite decimal number.
/// \throws FormatError naming the file, line, column and the bad text.
double parse_cell(std::string_view cell, const LineReader& reader,
                  std::size_t column, std::string_view column_name);

/// Parses an integer cell. \throws FormatError like parse_cell.
long parse_integer(std::string_view cell, const LineReader& reader,
                   std::size_t column, std::string_view column_name);

/// Appends `v` in its shortest round-trip form ("" for NaN) to `out`.
void append_number(std::string& out, double v);

/// True when the name marks an unlabeled fragment (Vicon style "*12").
inline bool is_unlabeled_name(const std::string& name) {
    return !name.empty() && name[0] == '*';
}

}  // namespace detail
}  // namespace facecap_pcl
