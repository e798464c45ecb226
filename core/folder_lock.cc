#include "core/folder_lock.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>

#include "core/error.h"

namespace mgps {
namespace fs = std::filesystem;

std::string FolderLock::LockPath(const std::string& folder, const std::string& name) {
  return (fs::path(folder) / name).string();
}

FolderLock::FolderLock(const std::string& folder, Mode mode, const std::string& stage, const std::string& name) {
  std::error_code ec;
  fs::create_directories(folder, ec);
  if (ec) throw FileError(folder, "cannot create folder: " + ec.message());
  const std::string path = LockPath(folder, name);
  fd_ = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd_ < 0) throw FileError(path, std::string("cannot open the folder's lock file: ") + std::strerror(errno));
  const int op = (mode == Mode::kExclusive ? LOCK_EX : LOCK_SH) | LOCK_NB;
  int rc;
  do {
    rc = ::flock(fd_, op);
  } while (rc != 0 && errno == EINTR);
  if (rc != 0) {
    const int err = errno;
    std::string holder;
    char buf[128] = {0};
    const ssize_t n = ::pread(fd_, buf, sizeof(buf) - 1, 0);
    if (n > 0) {
      holder = std::string(buf, static_cast<size_t>(n));
      while (!holder.empty() && (holder.back() == '\n' || holder.back() == '\0')) holder.pop_back();
    }
    ::close(fd_);
    fd_ = -1;
    if (err != EWOULDBLOCK) throw FileError(path, std::string("cannot lock: ") + std::strerror(err));
    throw FileError(name == kDefaultName ? folder : path, "in use by another mgps process" +
                                (holder.empty() ? std::string() : " (the last to write it: " + holder + ")") +
                                ": " + stage + " does not " + (mode == Mode::kExclusive ? "write" : "read") +
                                " a folder another stage is writing or reading; wait for it to finish, or stop it");
  }
  if (mode == Mode::kExclusive) {
    // Who holds it, for the message of the next one (best effort).
    const std::string who = "mgps " + stage + ", pid " + std::to_string(::getpid()) + "\n";
    if (::ftruncate(fd_, 0) == 0) {
      const ssize_t w = ::pwrite(fd_, who.data(), who.size(), 0);
      (void)w;
    }
  }
}

FolderLock::~FolderLock() {
  if (fd_ >= 0) ::close(fd_);  // releases the lock
}

}  // namespace mgps
