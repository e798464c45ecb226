// The common binary container of mgps files and atomic file writing.
//
// Layout (little endian), 32 bytes then the payload:
//   char     magic[8]       e.g. "MGPSFEAT"
//   uint32   version        format version of that magic
//   uint32   flags          reserved, 0
//   uint64   payload_size   bytes after the header
//   uint64   checksum       FNV-1a 64 of the payload
// Readers reject a foreign magic, an unknown version, a size that does not match the file and a
// checksum mismatch, each with a message naming the file.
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

// Writes bytes to path atomically: a temporary file beside it, flushed, then renamed.
// Creates missing parent folders. Throws FileError on failure (the temporary is removed).
void WriteFileAtomic(const std::string& path, const std::string& bytes);

// A temporary path beside `path` for writers that need a file name (OpenImageIO, OpenCV);
// Commit() renames it into place, the destructor removes it if not committed.
class AtomicFile {
 public:
  explicit AtomicFile(const std::string& path);
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;
  const std::string& temp_path() const { return temp_path_; }
  void Commit();

 private:
  std::string path_;
  std::string temp_path_;
  bool committed_ = false;
};

// Reads a whole file; throws FileError if it cannot be opened.
std::string ReadFileBytes(const std::string& path);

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
// [min_version, max_version]), size and checksum. Returns the payload; *version gets the version.
std::string ReadBinaryFile(const std::string& path, const char magic[8], uint32_t min_version,
                           uint32_t max_version, uint32_t* version = nullptr);

}  // namespace mgps
