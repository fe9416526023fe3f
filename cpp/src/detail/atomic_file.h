// SPDX-License-Identifier: MIT
// facecap_pcl (private): atomic writes. Data goes to a temporary file in the
// target's folder, which is renamed over the target only once complete, so a
// failed or killed write never leaves a half-written or lost file.
#pragma once

#include <fstream>
#include <string>

namespace facecap_pcl {
namespace detail {

class AtomicFile {
public:
    /// \throws IoError when `path` is the same file as `source_path` (the
    /// file the data was read from), or when the temporary cannot be made.
    AtomicFile(const std::string& path, const std::string& source_path);
    ~AtomicFile();  ///< removes the temporary if commit() was not reached
    AtomicFile(const AtomicFile&) = delete;
    AtomicFile& operator=(const AtomicFile&) = delete;

    /// The temporary's path, for libraries that write to a path themselves.
    const std::string& temp_path() const { return temp_; }
    /// A stream on the temporary (opened on first use).
    std::ofstream& stream();
    /// Flushes, closes and renames the temporary onto the target.
    /// \throws IoError on any failure (the target is then untouched).
    void commit();

private:
    std::string path_;
    std::string temp_;
    std::ofstream out_;
    bool committed_ = false;
};

/// \throws IoError when writing `path` would overwrite `source_path`.
void refuse_overwriting_source(const std::string& path, const std::string& source_path);

}  // namespace detail
}  // namespace facecap_pcl
