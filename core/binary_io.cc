#include "core/binary_io.h"

#include <dirent.h>
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>

#include "core/error.h"

namespace mgps {
namespace fs = std::filesystem;

uint64_t Fnv1a64(const void* data, size_t size, uint64_t hash) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (size_t i = 0; i < size; ++i) {
    hash ^= p[i];
    hash *= 1099511628211ull;
  }
  return hash;
}

namespace {

std::string TempPathFor(const std::string& path) {
  static std::atomic<uint64_t> counter{0};
  std::ostringstream s;
  s << path << ".tmp." << getpid() << "." << counter++;
  return s.str();
}

void EnsureParent(const std::string& path) {
  const fs::path parent = fs::path(path).parent_path();
  if (parent.empty()) return;
  std::error_code ec;
  fs::create_directories(parent, ec);
  if (ec) throw FileError(parent.string(), "cannot create folder: " + ec.message());
}

// The final target of a chain of symbolic links (the path itself if it is none); the target
// need not exist. Relative link targets are relative to the link's folder.
fs::path FollowLinks(const std::string& path) {
  fs::path p = path;
  for (int hops = 0; hops < 40; ++hops) {
    std::error_code ec;
    if (!fs::is_symlink(fs::symlink_status(p, ec)) || ec) return p;
    const fs::path to = fs::read_symlink(p, ec);
    if (ec) throw FileError(p.string(), "cannot read the symbolic link: " + ec.message());
    p = to.is_absolute() ? to : p.parent_path() / to;
  }
  throw FileError(path, "too many levels of symbolic links");
}

// "123" -> 123 for a decimal of 1..10 digits without sign; else -1.
long long ParseDecimal(const std::string& s) {
  if (s.empty() || s.size() > 10) return -1;
  long long v = 0;
  for (char c : s) {
    if (c < '0' || c > '9') return -1;
    v = 10 * v + (c - '0');
  }
  return v;
}

}  // namespace

size_t RemoveStaleTemporaries(const std::string& path) {
  const fs::path p(path);
  const std::string prefix = p.filename().string() + ".tmp.";
  const fs::path dir = p.parent_path().empty() ? fs::path(".") : p.parent_path();
  // readdir rather than directory_iterator: this runs before every write, in folders of
  // thousands of .feat files, and only names are needed (2-3x faster).
  DIR* stream = opendir(dir.c_str());
  if (!stream) return 0;
  std::vector<fs::path> stale;
  while (const dirent* entry = readdir(stream)) {
    const char* name = entry->d_name;
    if (std::strncmp(name, prefix.c_str(), prefix.size()) != 0) continue;
    const std::string rest = name + prefix.size();
    const size_t dot = rest.find('.');
    if (dot == std::string::npos) continue;
    const long long pid = ParseDecimal(rest.substr(0, dot));
    if (pid <= 0 || pid > std::numeric_limits<pid_t>::max() || ParseDecimal(rest.substr(dot + 1)) < 0) continue;
    if (static_cast<pid_t>(pid) == getpid()) continue;
    if (kill(static_cast<pid_t>(pid), 0) == 0 || errno != ESRCH) continue;  // alive (or not ours)
    stale.push_back(dir / name);
  }
  closedir(stream);
  size_t removed = 0;
  for (const fs::path& f : stale) {
    std::error_code ec;
    if (fs::is_regular_file(fs::symlink_status(f, ec)) && !ec) removed += fs::remove(f, ec) && !ec;
  }
  return removed;
}

AtomicFile::AtomicFile(const std::string& path) : path_(path), target_(FollowLinks(path).string()) {
  std::error_code ec;
  const fs::file_status status = fs::status(target_, ec);
  if (fs::is_directory(status)) throw FileError(path, "is a folder, not a file");
  if (fs::exists(status) && !fs::is_regular_file(status)) {
    // A device, FIFO or socket: replacing it would destroy it (think of /dev/null as root).
    in_place_ = true;
    temp_path_ = target_;
    return;
  }
  EnsureParent(target_);
  RemoveStaleTemporaries(target_);
  temp_path_ = TempPathFor(target_);
}

AtomicFile::~AtomicFile() {
  if (!committed_ && !in_place_) std::remove(temp_path_.c_str());
}

void AtomicFile::Commit() {
  if (!in_place_) {
    std::error_code ec;
    fs::rename(temp_path_, target_, ec);
    if (ec) throw FileError(path_, "cannot rename temporary file into place: " + ec.message());
  }
  committed_ = true;
}

void WriteFileAtomic(const std::string& path, const std::string& bytes) {
  AtomicFile file(path);
  {
    std::ofstream out(file.temp_path(), std::ios::binary | std::ios::trunc);
    if (!out) throw FileError(path, "cannot open for writing");
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    out.flush();
    if (!out) throw FileError(path, "write failed (disk full?)");
  }
  file.Commit();
}

namespace {

// The path made absolute, its existing part resolved (symlinks, `.`, `..`).
fs::path Resolved(const std::string& path) {
  std::error_code ec;
  const fs::path absolute = fs::absolute(path, ec);
  if (ec) return fs::path(path).lexically_normal();
  const fs::path resolved = fs::weakly_canonical(absolute, ec);
  return ec ? absolute.lexically_normal() : resolved;
}

bool SameFile(const std::string& a, const std::string& b) {
  std::error_code ec;
  if (fs::exists(a, ec) && fs::exists(b, ec)) {
    const bool same = fs::equivalent(a, b, ec);
    if (!ec) return same;
  }
  return Resolved(a) == Resolved(b);
}

}  // namespace

void RefuseOutputIsInput(const std::string& output, const std::vector<std::string>& inputs,
                         const std::string& stage) {
  if (output.empty()) return;
  std::error_code ec;
  const fs::file_status status = fs::status(output, ec);
  if (fs::exists(status) && !fs::is_regular_file(status) && !fs::is_directory(status)) return;
  for (const std::string& input : inputs) {
    if (input.empty() || !SameFile(output, input)) continue;
    throw UsageError(stage + ": the output " + output + " is also an input (" + input +
                     "); writing it would destroy the input: choose another output");
  }
}

std::string ReadFileBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw FileError(path, fs::exists(path) ? "cannot open for reading" : "no such file");
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

void ByteReader::GetBytes(void* out, size_t size) {
  if (size > size_ - pos_) throw FileError(path_, "truncated: payload ends early");
  if (size) std::memcpy(out, data_ + pos_, size);
  pos_ += size;
}

void WriteBinaryFile(const std::string& path, const char magic[8], uint32_t version,
                     const std::string& payload) {
  ByteWriter w;
  w.PutBytes(magic, 8);
  w.Put<uint32_t>(version);
  w.Put<uint32_t>(0);
  w.Put<uint64_t>(payload.size());
  w.Put<uint64_t>(Fnv1a64(payload.data(), payload.size()));
  w.PutBytes(payload.data(), payload.size());
  WriteFileAtomic(path, w.bytes());
}

std::string ReadBinaryFile(const std::string& path, const char magic[8], uint32_t min_version,
                           uint32_t max_version, uint32_t* version) {
  std::string bytes = ReadFileBytes(path);
  const std::string expected(magic, 8);
  if (bytes.size() < kBinaryHeaderSize) {
    if (bytes.size() >= 8 && bytes.compare(0, 8, expected) != 0)
      throw FileError(path, "not a " + expected + " file (wrong magic)");
    throw FileError(path, "truncated: " + std::to_string(bytes.size()) +
                              " bytes, shorter than the 32-byte header");
  }
  if (bytes.compare(0, 8, expected) != 0)
    throw FileError(path, "not a " + expected + " file (wrong magic)");
  ByteReader header(path, bytes.data() + 8, kBinaryHeaderSize - 8);
  const uint32_t file_version = header.Get<uint32_t>();
  const uint32_t flags = header.Get<uint32_t>();
  const uint64_t payload_size = header.Get<uint64_t>();
  const uint64_t checksum = header.Get<uint64_t>();
  if (file_version < min_version || file_version > max_version) {
    throw FileError(path, expected + " format version " + std::to_string(file_version) +
                              " is not supported (this mgps reads " +
                              std::to_string(min_version) + ".." + std::to_string(max_version) +
                              ")");
  }
  if (flags != 0) {
    char hex[16];
    std::snprintf(hex, sizeof(hex), "0x%08x", flags);
    throw FileError(path, std::string("unknown header flags ") + hex +
                              " (this mgps writes and reads only 0; a newer writer or a corrupt file)");
  }
  const uint64_t actual = bytes.size() - kBinaryHeaderSize;
  if (actual != payload_size) {
    throw FileError(path, (actual < payload_size ? "truncated: " : "trailing bytes: ") +
                              std::string("header says ") + std::to_string(payload_size) +
                              " payload bytes, file has " + std::to_string(actual));
  }
  if (Fnv1a64(bytes.data() + kBinaryHeaderSize, actual) != checksum)
    throw FileError(path, "checksum mismatch (corrupt file)");
  if (version) *version = file_version;
  return bytes.substr(kBinaryHeaderSize);
}

}  // namespace mgps
