// The common binary container of mgps files, atomic file writing and the output-is-input guard.
//
// Layout (little endian), 32 bytes then the payload:
//   char     magic[8]       e.g. "MGPSFEAT"
//   uint32   version        format version of that magic
//   uint32   flags          reserved, 0 (readers refuse any other value)
//   uint64   payload_size   bytes after the header
//   uint64   checksum       FNV-1a 64 of the payload
// Readers reject a foreign magic, an unknown version, nonzero (unknown) flags, a size that does
// not match the file and a checksum mismatch, each with a message naming the file.
#pragma once

#include <cstdint>
#include <cstring>
#include <functional>
#include <string>
#include <vector>

namespace mgps {

constexpr size_t kBinaryHeaderSize = 32;

// FNV-1a 64-bit hash of a byte range.
uint64_t Fnv1a64(const void* data, size_t size, uint64_t hash = 14695981039346656037ull);

// Writes bytes to path (see AtomicFile for what "path" may be). Creates missing parent folders.
// Throws FileError on failure (a temporary is removed).
void WriteFileAtomic(const std::string& path, const std::string& bytes);

// Where an output's bytes go, for writers that need a file name (OpenImageIO, OpenCV):
//  - a new path or a regular file: a temporary `TARGET.tmp.PID.N` beside it, renamed into place
//    by Commit() (readers see the old file or the new one, never a half-written one); the
//    destructor removes the temporary if not committed;
//  - a symbolic link: followed to its final target (which may not exist yet), and that target is
//    replaced as above, so the link stays a link;
//  - a character or block device, a FIFO or a socket (e.g. /dev/null): written in place, no
//    temporary and no rename (temp_path() is the path itself, Commit() does nothing);
//  - a folder: FileError.
// Before a temporary is made, stale temporaries of the same target are removed
// (RemoveStaleTemporaries). Creates missing parent folders; throws FileError.
class AtomicFile {
 public:
  explicit AtomicFile(const std::string& path);
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;
  // The name to write to.
  const std::string& temp_path() const { return temp_path_; }
  // The file finally written: the path with its symbolic links followed.
  const std::string& target() const { return target_; }
  // True for a device, FIFO or socket: written in place.
  bool in_place() const { return in_place_; }
  void Commit();

 private:
  std::string path_;
  std::string target_;
  std::string temp_path_;
  bool in_place_ = false;
  bool committed_ = false;
};

// Removes the temporaries `BASENAME.tmp.PID.N` (PID and N decimal, nothing else in the name)
// that a killed writer of `path` left in its folder, when process PID no longer exists
// (kill(PID, 0) fails with ESRCH). Temporaries of this process and of live processes are kept.
// PIDs are those of this machine (PID namespace): do not share a folder being written between
// machines. Returns the number removed; errors are ignored (another process may be cleaning up).
// Costs one listing of the folder (readdir; about 5 ms per 10 000 entries on the build machine).
// AtomicFile does the same, but lists each folder only once per process (so a stage writing N
// files into one folder costs one listing, not N): a temporary that a writer killed after that
// listing left stays until the next process writes the folder.
size_t RemoveStaleTemporaries(const std::string& path);

// The guard of stages that read and write files: throws UsageError ("STAGE: the output OUTPUT is
// also an input (INPUT) ...") if `output` names the same file or folder as one of `inputs`, as
// std::filesystem::equivalent says when both exist (hard links, symlinks, `./a` vs `a`), else by
// their paths with the existing part resolved (weakly_canonical). Empty inputs are skipped, and
// so is an output that exists and is a device or FIFO (writing to it destroys nothing).
void RefuseOutputIsInput(const std::string& output, const std::vector<std::string>& inputs,
                         const std::string& stage);

// The most a text file (CSV tables, capture.json, lists, settings) may hold: far beyond any real
// one (a frames.csv of 10^6 frames is about 100 MiB), small enough that /dev/zero or an endless
// FIFO given as input ends with an error rather than filling memory.
constexpr uint64_t kMaxTextFileBytes = uint64_t(1) << 30;
// The largest payload a binary file may claim (a .mgpsdb of 10^6 map images is about 4 GiB).
constexpr uint64_t kMaxBinaryPayload = uint64_t(1) << 36;

// Reads a whole file (a regular file, FIFO or device), at most max_bytes; throws FileError if it
// cannot be opened, is a folder, or holds more (regular files are refused by size before reading).
std::string ReadFileBytes(const std::string& path, uint64_t max_bytes = kMaxTextFileBytes);

// Appends plain values to a byte buffer.
class ByteWriter {
 public:
  template <typename T>
  void Put(const T& value) {
    const size_t at = bytes_.size();
    bytes_.resize(at + sizeof(T));
    std::memcpy(&bytes_[at], &value, sizeof(T));
  }
  void PutBytes(const void* data, size_t size) {
    const size_t at = bytes_.size();
    bytes_.resize(at + size);
    if (size) std::memcpy(&bytes_[at], data, size);
  }
  // A uint32 length, then the bytes (ByteReader::GetString reads it).
  void PutString(const std::string& s) {
    Put<uint32_t>(static_cast<uint32_t>(s.size()));
    PutBytes(s.data(), s.size());
  }
  const std::string& bytes() const { return bytes_; }

 private:
  std::string bytes_;
};

// Reads plain values from a byte range with bounds checks; overruns throw FileError(path).
class ByteReader {
 public:
  ByteReader(const std::string& path, const char* data, size_t size)
      : path_(path), data_(data), size_(size) {}
  template <typename T>
  T Get() {
    T value;
    GetBytes(&value, sizeof(T));
    return value;
  }
  void GetBytes(void* out, size_t size);
  // A string written by ByteWriter::PutString; a length past the end throws FileError.
  std::string GetString();
  size_t remaining() const { return size_ - pos_; }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  const char* data_;
  size_t size_;
  size_t pos_ = 0;
};

// Frames a payload with the header and writes it atomically.
void WriteBinaryFile(const std::string& path, const char magic[8], uint32_t version,
                     const std::string& payload);

// Reads a file written by WriteBinaryFile, validating magic, version (must be in
// [min_version, max_version]), flags (must be 0), size and checksum. Returns the payload; *version gets the version.
// Reads the header first and then no more than its payload size (refused beyond
// kMaxBinaryPayload, and against the file's size for a regular file before reading), so a
// device or FIFO (--db /dev/zero) ends with an error after at most that many bytes.
std::string ReadBinaryFile(const std::string& path, const char magic[8], uint32_t min_version,
                           uint32_t max_version, uint32_t* version = nullptr);

}  // namespace mgps
