// SPDX-License-Identifier: MIT
// facecap_pcl: error types shared by every stage and reader.
#pragma once

#include <stdexcept>
#include <string>

namespace facecap_pcl {

/// A file could not be opened, read or written (missing file, permission,
/// failed rename). Python sees it as `facecap_pcl.IoError`, an `OSError`.
class IoError : public std::runtime_error {
public:
    using std::runtime_error::runtime_error;
};

/// A file was opened but its content is truncated, malformed or inconsistent.
/// The message names the file and where it failed (line, column, frame).
/// Python sees it as `facecap_pcl.FormatError`, a `ValueError`.
class FormatError : public std::runtime_error {
public:
    using std::runtime_error::runtime_error;
};

}  // namespace facecap_pcl
