// Write aside, then switch: a file that grainca will read back is written under a
// temporary name, closed, fsync'd, and only then renamed into place (rename(2)
// replaces its target atomically), after which its directory is fsync'd. A named
// file is never modified again, so at any instant it is either absent or whole.
#pragma once

#include "hdf5.hpp"

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <dirent.h>
#include <fcntl.h>
#include <fstream>
#include <string>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>
#include <vector>

namespace grainca::io {

inline std::string errno_text() { return std::strerror(errno); }

inline bool exists(const std::string& p) {
    struct stat st;
    return ::lstat(p.c_str(), &st) == 0;
}

inline bool is_dir(const std::string& p) {
    struct stat st;
    return ::stat(p.c_str(), &st) == 0 && S_ISDIR(st.st_mode);
}

inline std::string parent_dir(const std::string& p) {
    const auto k = p.find_last_of('/');
    if (k == std::string::npos) return ".";
    if (k == 0) return "/";
    return p.substr(0, k);
}

inline std::string base_name(const std::string& p) {
    const auto k = p.find_last_of('/');
    return k == std::string::npos ? p : p.substr(k + 1);
}

inline void fsync_path(const std::string& p, bool directory) {
    const int fd = ::open(p.c_str(), directory ? (O_RDONLY | O_DIRECTORY) : O_RDONLY);
    if (fd < 0) throw IoError("cannot open " + p + " to sync it: " + errno_text());
    const int r = ::fsync(fd);
    const int e = errno;
    ::close(fd);
    // Some file systems cannot sync a directory; the rename is still atomic there.
    if (r != 0 && !(directory && (e == EINVAL || e == EBADF)))
        throw IoError("cannot sync " + p + ": " + std::strerror(e));
}

// Makes `tmp` durable and renames it to `target`.
inline void publish(const std::string& tmp, const std::string& target) {
    fsync_path(tmp, false);
    if (std::rename(tmp.c_str(), target.c_str()) != 0)
        throw IoError("cannot rename " + tmp + " to " + target + ": " + errno_text());
    fsync_path(parent_dir(target), true);
}

// Every write(2) and the close(2) checked: a full disk is an IoError, and the
// temporary file is removed.
inline void write_text_durably(const std::string& target, const std::string& text) {
    const std::string tmp = target + ".tmp";
    const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0666);
    if (fd < 0) throw IoError("cannot create " + tmp + ": " + errno_text());
    std::size_t done = 0;
    int err = 0;
    while (done < text.size()) {
        const ssize_t n = ::write(fd, text.data() + done, text.size() - done);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) {
            err = n < 0 ? errno : ENOSPC;
            break;
        }
        done += static_cast<std::size_t>(n);
    }
    if (!err && ::fsync(fd) != 0) err = errno;
    if (::close(fd) != 0 && !err) err = errno;
    if (err) {
        std::remove(tmp.c_str());
        throw IoError("cannot write " + tmp + ": " + std::strerror(err));
    }
    try {
        publish(tmp, target);
    } catch (...) {
        std::remove(tmp.c_str());
        throw;
    }
}

inline void remove_if_exists(const std::string& p) {
    if (std::remove(p.c_str()) != 0 && errno != ENOENT) throw IoError("cannot remove " + p + ": " + errno_text());
}

inline std::vector<std::string> list_dir(const std::string& dir) {
    std::vector<std::string> out;
    DIR* d = ::opendir(dir.c_str());
    if (!d) return out;
    while (dirent* e = ::readdir(d)) {
        const std::string n = e->d_name;
        if (n != "." && n != "..") out.push_back(n);
    }
    ::closedir(d);
    return out;
}

// Removes a directory of plain files (a run directory), if it exists.
inline void remove_flat_dir(const std::string& dir) {
    if (!is_dir(dir)) return;
    for (const std::string& n : list_dir(dir)) remove_if_exists(dir + "/" + n);
    if (::rmdir(dir.c_str()) != 0 && errno != ENOENT) throw IoError("cannot remove " + dir + ": " + errno_text());
}

// Creates a directory under `target + ".tmp"`, lets `fill` write into it, and renames
// it to `target`: the directory appears whole or not at all.
template <class F>
void create_dir_durably(const std::string& target, F&& fill) {
    const std::string tmp = target + ".tmp";
    remove_flat_dir(tmp);
    if (::mkdir(tmp.c_str(), 0777) != 0) throw IoError("cannot create " + tmp + ": " + errno_text());
    try {
        fill(tmp);
        fsync_path(tmp, true);
    } catch (...) {
        try {
            remove_flat_dir(tmp);  // nothing was created
        } catch (const IoError&) {
        }
        throw;
    }
    if (std::rename(tmp.c_str(), target.c_str()) != 0)
        throw IoError("cannot rename " + tmp + " to " + target + ": " + errno_text());
    fsync_path(parent_dir(target), true);
}

// An exclusive lock on a run directory for as long as one process runs it: a second
// grainca on the same run is refused. The kernel drops it when the process dies, even
// by kill -9, so a lock never outlives its holder.
class DirLock {
  public:
    DirLock() = default;
    explicit DirLock(const std::string& dir) {
        fd_ = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY);
        if (fd_ < 0) throw IoError("cannot open " + dir + ": " + errno_text());
        if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
            const int e = errno;
            ::close(fd_);
            fd_ = -1;
            if (e == EWOULDBLOCK) throw FileError(dir + "/ is being run by another grainca process");
            throw IoError("cannot lock " + dir + ": " + std::strerror(e));
        }
    }
    DirLock(DirLock&& o) noexcept : fd_(o.fd_) { o.fd_ = -1; }
    DirLock& operator=(DirLock&& o) noexcept {
        if (this != &o) {
            release();
            fd_ = o.fd_;
            o.fd_ = -1;
        }
        return *this;
    }
    DirLock(const DirLock&) = delete;
    DirLock& operator=(const DirLock&) = delete;
    ~DirLock() { release(); }
    void release() {
        if (fd_ >= 0) ::close(fd_);
        fd_ = -1;
    }

  private:
    int fd_ = -1;
};

}  // namespace grainca::io
