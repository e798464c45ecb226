#include "core/binary_io.h"

#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <filesystem>
#include <fstream>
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

}  // namespace

AtomicFile::AtomicFile(const std::string& path) : path_(path), temp_path_(TempPathFor(path)) {
  EnsureParent(path);
}

AtomicFile::~AtomicFile() {
  if (!committed_) std::remove(temp_path_.c_str());
}

void AtomicFile::Commit() {
  std::error_code ec;
  fs::rename(temp_path_, path_, ec);
  if (ec) throw FileError(path_, "cannot rename temporary file into place: " + ec.message());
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
  header.Get<uint32_t>();
  const uint64_t payload_size = header.Get<uint64_t>();
  const uint64_t checksum = header.Get<uint64_t>();
  if (file_version < min_version || file_version > max_version) {
    throw FileError(path, expected + " format version " + std::to_string(file_version) +
                              " is not supported (this mgps reads " +
                              std::to_string(min_version) + ".." + std::to_string(max_version) +
                              ")");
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
