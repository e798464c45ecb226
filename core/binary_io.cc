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
#include <map>
#include <mutex>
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

namespace {

// The base name of a temporary `BASE.tmp.PID.N` of a process that no longer exists, or "".
std::string StaleTemporaryBase(const std::string& name) {
  const size_t n_dot = name.rfind('.');
  if (n_dot == std::string::npos || n_dot == 0) return "";
  const size_t pid_dot = name.rfind('.', n_dot - 1);
  if (pid_dot == std::string::npos || pid_dot < 4 || name.compare(pid_dot - 4, 4, ".tmp") != 0) return "";
  const long long pid = ParseDecimal(name.substr(pid_dot + 1, n_dot - pid_dot - 1));
  if (pid <= 0 || pid > std::numeric_limits<pid_t>::max() || ParseDecimal(name.substr(n_dot + 1)) < 0) return "";
  if (static_cast<pid_t>(pid) == getpid()) return "";
  if (kill(static_cast<pid_t>(pid), 0) == 0 || errno != ESRCH) return "";  // alive (or not ours)
  return name.substr(0, pid_dot - 4);
}

// Every stale temporary of a folder, by the base name of its target. readdir rather than
// directory_iterator: only names are needed (2-3x faster in folders of thousands of files).
std::map<std::string, std::vector<fs::path>> ListStaleTemporaries(const fs::path& dir) {
  std::map<std::string, std::vector<fs::path>> stale;
  DIR* stream = opendir(dir.c_str());
  if (!stream) return stale;
  while (const dirent* entry = readdir(stream)) {
    const std::string base = StaleTemporaryBase(entry->d_name);
    if (!base.empty()) stale[base].push_back(dir / entry->d_name);
  }
  closedir(stream);
  return stale;
}

size_t RemoveFiles(const std::vector<fs::path>& files) {
  size_t removed = 0;
  for (const fs::path& f : files) {
    std::error_code ec;
    if (fs::is_regular_file(fs::symlink_status(f, ec)) && !ec) removed += fs::remove(f, ec) && !ec;
  }
  return removed;
}

fs::path FolderOf(const fs::path& p) { return p.parent_path().empty() ? fs::path(".") : p.parent_path(); }

// AtomicFile's clean-up: each folder is listed once per process (a stage writing 100 000 .feat
// files into one folder would otherwise list it 100 000 times); a target's stale temporaries
// found then are removed when that target is first written.
void RemoveStaleTemporariesOnce(const std::string& path) {
  static std::mutex mutex;
  static std::map<std::string, std::map<std::string, std::vector<fs::path>>> listed;
  const fs::path p(path);
  std::vector<fs::path> stale;
  {
    std::lock_guard<std::mutex> lock(mutex);
    const std::string dir = FolderOf(p).string();
    auto it = listed.find(dir);
    if (it == listed.end()) it = listed.emplace(dir, ListStaleTemporaries(dir)).first;
    auto entry = it->second.find(p.filename().string());
    if (entry == it->second.end()) return;
    stale = std::move(entry->second);
    it->second.erase(entry);
  }
  RemoveFiles(stale);
}

}  // namespace

size_t RemoveStaleTemporaries(const std::string& path) {
  const fs::path p(path);
  const auto stale = ListStaleTemporaries(FolderOf(p));
  const auto it = stale.find(p.filename().string());
  return it == stale.end() ? 0 : RemoveFiles(it->second);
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
  RemoveStaleTemporariesOnce(target_);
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

namespace {

// Reads up to `size` bytes (fewer at the end of the file); throws on a read error.
size_t ReadUpTo(std::istream& in, const std::string& path, char* out, size_t size) {
  size_t got = 0;
  while (got < size && in) {
    const size_t chunk = std::min<size_t>(size - got, size_t(1) << 24);
    in.read(out + got, static_cast<std::streamsize>(chunk));
    got += static_cast<size_t>(in.gcount());
  }
  if (in.bad()) throw FileError(path, "read error");
  return got;
}

std::ifstream OpenForReading(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw FileError(path, fs::exists(path) ? "cannot open for reading" : "no such file");
  return in;
}

std::string TooLarge(uint64_t max_bytes) {
  return "larger than " + std::to_string(max_bytes) +
         " bytes, the most this reader takes (a device or an endless stream?)";
}

}  // namespace

std::string ReadFileBytes(const std::string& path, uint64_t max_bytes) {
  std::error_code ec;
  if (fs::is_directory(path, ec)) throw FileError(path, "is a folder, not a file");
  std::ifstream in = OpenForReading(path);
  const bool regular = fs::is_regular_file(path, ec);
  if (regular) {
    const uintmax_t size = fs::file_size(path, ec);
    if (!ec && size > max_bytes) throw FileError(path, TooLarge(max_bytes));
  }
  // Chunks: a FIFO or device has no size to check first, so stop at the bound.
  std::string bytes;
  for (;;) {
    const size_t at = bytes.size();
    const size_t chunk = static_cast<size_t>(std::min<uint64_t>(max_bytes + 1 - at, uint64_t(1) << 20));
    bytes.resize(at + chunk);
    const size_t got = ReadUpTo(in, path, &bytes[at], chunk);
    bytes.resize(at + got);
    if (bytes.size() > max_bytes) throw FileError(path, TooLarge(max_bytes));
    if (got < chunk) break;
  }
  return bytes;
}

void ByteReader::GetBytes(void* out, size_t size) {
  if (size > size_ - pos_) throw FileError(path_, "truncated: payload ends early");
  if (size) std::memcpy(out, data_ + pos_, size);
  pos_ += size;
}

std::string ByteReader::GetString() {
  const uint32_t n = Get<uint32_t>();
  if (n > remaining()) throw FileError(path_, "truncated string field");
  std::string s(n, '\0');
  if (n) GetBytes(&s[0], n);
  return s;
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
  // Every read is bounded by the header's sizes and the file's: /dev/zero or a FIFO as input
  // ends with an error, never an endless read.
  std::error_code ec;
  if (fs::is_directory(path, ec)) throw FileError(path, "is a folder, not a file");
  std::ifstream in = OpenForReading(path);
  const std::string expected(magic, 8);
  char head[kBinaryHeaderSize];
  const size_t got = ReadUpTo(in, path, head, kBinaryHeaderSize);
  if (got < kBinaryHeaderSize) {
    if (got >= 8 && std::memcmp(head, magic, 8) != 0) throw FileError(path, "not a " + expected + " file (wrong magic)");
    throw FileError(path, "truncated: " + std::to_string(got) + " bytes, shorter than the 32-byte header");
  }
  if (std::memcmp(head, magic, 8) != 0) throw FileError(path, "not a " + expected + " file (wrong magic)");
  ByteReader header(path, head + 8, kBinaryHeaderSize - 8);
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
  auto mismatch = [&](uint64_t actual, bool more) {
    return FileError(path, (more ? "trailing bytes: " : "truncated: ") + std::string("header says ") +
                               std::to_string(payload_size) + " payload bytes, file has " +
                               (more ? "more" : std::to_string(actual)));
  };
  const bool regular = fs::is_regular_file(path, ec);
  if (regular) {
    const uintmax_t size = fs::file_size(path, ec);
    if (!ec && size - kBinaryHeaderSize != payload_size) {
      const uint64_t actual = size - kBinaryHeaderSize;
      throw FileError(path, (actual < payload_size ? "truncated: " : "trailing bytes: ") +
                                std::string("header says ") + std::to_string(payload_size) +
                                " payload bytes, file has " + std::to_string(actual));
    }
  }
  if (payload_size > kMaxBinaryPayload)
    throw FileError(path, "header says " + std::to_string(payload_size) + " payload bytes, more than the " +
                              std::to_string(kMaxBinaryPayload) + " this mgps reads (corrupt file)");
  // Grown as bytes arrive, so a header that lies about a stream costs only what the stream holds.
  std::string payload;
  if (regular) payload.reserve(payload_size);  // its size was checked against the header's
  while (payload.size() < payload_size) {
    const size_t at = payload.size();
    const size_t chunk = static_cast<size_t>(std::min<uint64_t>(payload_size - at, uint64_t(1) << 24));
    payload.resize(at + chunk);
    const size_t n = ReadUpTo(in, path, &payload[at], chunk);
    if (n < chunk) throw mismatch(at + n, false);
  }
  char extra;
  if (ReadUpTo(in, path, &extra, 1) != 0) throw mismatch(0, true);
  if (Fnv1a64(payload.data(), payload.size()) != checksum)
    throw FileError(path, "checksum mismatch (corrupt file)");
  if (version) *version = file_version;
  return payload;
}

}  // namespace mgps
