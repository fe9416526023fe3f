// SPDX-License-Identifier: MIT
// facecap_pcl (private): atomic writes.
#include "detail/atomic_file.h"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <filesystem>
#include <system_error>

#include "facecap_pcl/errors.h"

namespace fs = std::filesystem;

namespace facecap_pcl {
namespace detail {
namespace {

// Flush a file (or folder) to the disk: after the rename, a power cut must
// find the old file or the whole new one, never an empty name.
bool sync_path(const std::string& path, bool folder) {
    const int fd = ::open(path.c_str(), folder ? O_RDONLY | O_DIRECTORY : O_RDONLY);
    if (fd < 0) return false;
    const bool ok = ::fsync(fd) == 0;
    ::close(fd);
    return ok;
}

}  // namespace

void refuse_overwriting_source(const std::string& path, const std::string& source_path) {
    if (source_path.empty()) return;
    std::error_code ec;
    if (fs::exists(path, ec) && fs::equivalent(path, source_path, ec))
        throw IoError("refusing to write '" + path +
                      "': it is the file this take was read from; write to a "
                      "new path instead");
}

AtomicFile::AtomicFile(const std::string& path, const std::string& source_path) : path_(path) {
    refuse_overwriting_source(path, source_path);
    static std::atomic<unsigned> counter{0};
    const fs::path target(path);
    if (target.filename().empty()) throw IoError("cannot write '" + path + "': not a file name");
    const fs::path dir = target.parent_path().empty() ? fs::path(".") : target.parent_path();
    std::error_code ec;
    if (!fs::is_directory(dir, ec))
        throw IoError("cannot write '" + path + "': folder '" + dir.string() + "' does not exist");
    if (fs::is_directory(target, ec)) throw IoError("cannot write '" + path + "': it is a folder");
    temp_ = (dir / ("." + target.filename().string() + ".tmp-" + std::to_string(::getpid()) + "-" +
                    std::to_string(counter++)))
                    .string();
}

AtomicFile::~AtomicFile() {
    if (!committed_) {
        if (out_.is_open()) out_.close();
        std::remove(temp_.c_str());
    }
}

std::ofstream& AtomicFile::stream() {
    if (!out_.is_open()) {
        out_.open(temp_, std::ios::binary | std::ios::trunc);
        if (!out_) throw IoError("cannot create '" + temp_ + "' to write '" + path_ + "'");
    }
    return out_;
}

void AtomicFile::commit() {
    if (out_.is_open()) {
        out_.flush();
        const bool ok = static_cast<bool>(out_);
        out_.close();
        if (!ok || out_.fail()) throw IoError("write error while writing '" + path_ + "' (disk full?)");
    }
    std::error_code ec;
    if (!fs::exists(temp_, ec)) throw IoError("nothing was written to '" + path_ + "'");
    if (!sync_path(temp_, false))
        throw IoError("cannot flush '" + temp_ + "' to the disk while writing '" + path_ + "'");
    fs::rename(temp_, path_, ec);
    if (ec) throw IoError("cannot move the new file onto '" + path_ + "': " + ec.message());
    committed_ = true;
    const fs::path dir = fs::path(path_).parent_path();
    sync_path(dir.empty() ? std::string(".") : dir.string(), true);  // best effort: the file is in place
}

}  // namespace detail
}  // namespace facecap_pcl
