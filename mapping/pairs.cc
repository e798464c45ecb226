#include "mapping/pairs.h"

#include <cstdio>
#include <filesystem>
#include <sstream>

#include "core/binary_io.h"
#include "core/error.h"

namespace mgps {
namespace fs = std::filesystem;
namespace {

constexpr char kPairsMagic[8] = {'M', 'G', 'P', 'S', 'P', 'A', 'I', 'R'};
constexpr uint32_t kPairsVersion = 2;  // 2: the overruled list

const char* KindName(PairKind kind) {
  return kind == PairKind::kLoop ? "loop" : "sequential";
}

PairKind KindFromCode(const std::string& path, uint32_t code) {
  if (code > 1) throw FileError(path, "unknown pair kind " + std::to_string(code));
  return static_cast<PairKind>(code);
}

}  // namespace

std::string PairsText(const PairsFile& file) {
  std::ostringstream t;
  t << "# mgps pairs (" << KindName(file.kind) << "): " << file.pairs.size() << " pairs\n";
  t << "# j_from_i moves an ideal pixel of frame i into frame j: p_j = R(theta) p_i + (tx, ty)\n";
  if (!file.unmatched.empty()) {
    t << "# unmatched frames:";
    for (FrameId f : file.unmatched) t << " " << f;
    t << "\n";
  }
  if (!file.failed_candidates.empty()) {
    t << "# failed candidates: " << file.failed_candidates.size() << "\n";
  }
  if (!file.overruled.empty()) {
    t << "# overruled pairs (the bridge check or the place test found them wrong):";
    for (const auto& e : file.overruled) t << " " << e.first << "-" << e.second;
    t << "\n";
  }
  t << "# i j kind inliers matches rms theta tx ty\n";
  char line[256];
  for (const FramePair& p : file.pairs) {
    std::snprintf(line, sizeof(line), "%d %d %s %d %d %.4f %.9f %.4f %.4f\n", p.i, p.j,
                  KindName(p.kind), p.inliers(), p.matches, p.rms, p.j_from_i.theta,
                  p.j_from_i.t.x(), p.j_from_i.t.y());
    t << line;
  }
  return t.str();
}

void WritePairs(const std::string& path, const PairsFile& file) {
  ByteWriter w;
  w.Put<uint32_t>(static_cast<uint32_t>(file.kind));
  w.Put<uint32_t>(static_cast<uint32_t>(file.pairs.size()));
  w.Put<uint32_t>(static_cast<uint32_t>(file.unmatched.size()));
  w.Put<uint32_t>(static_cast<uint32_t>(file.failed_candidates.size()));
  w.Put<uint32_t>(static_cast<uint32_t>(file.overruled.size()));
  for (const FramePair& p : file.pairs) {
    w.Put<int32_t>(p.i);
    w.Put<int32_t>(p.j);
    w.Put<uint32_t>(static_cast<uint32_t>(p.kind));
    w.Put<int32_t>(p.matches);
    w.Put<double>(p.j_from_i.theta);
    w.Put<double>(p.j_from_i.t.x());
    w.Put<double>(p.j_from_i.t.y());
    w.Put<double>(p.rms);
    w.Put<uint32_t>(static_cast<uint32_t>(p.correspondences.size()));
    for (const Correspondence& c : p.correspondences) {
      w.Put<float>(c.in_i.x());
      w.Put<float>(c.in_i.y());
      w.Put<float>(c.in_j.x());
      w.Put<float>(c.in_j.y());
    }
  }
  for (FrameId f : file.unmatched) w.Put<int32_t>(f);
  for (const auto* list : {&file.failed_candidates, &file.overruled}) {
    for (const auto& c : *list) {
      w.Put<int32_t>(c.first);
      w.Put<int32_t>(c.second);
    }
  }
  WriteBinaryFile(path, kPairsMagic, kPairsVersion, w.bytes());
  WriteFileAtomic(path + ".txt", PairsText(file));
}

PairsFile ReadPairs(const std::string& path) {
  uint32_t version = 0;
  const std::string payload = ReadBinaryFile(path, kPairsMagic, 1, kPairsVersion, &version);
  ByteReader r(path, payload.data(), payload.size());
  PairsFile file;
  file.kind = KindFromCode(path, r.Get<uint32_t>());
  const uint32_t n = r.Get<uint32_t>();
  const uint32_t n_unmatched = r.Get<uint32_t>();
  const uint32_t n_failed = r.Get<uint32_t>();
  const uint32_t n_overruled = version >= 2 ? r.Get<uint32_t>() : 0;
  // Each pair takes at least 56 bytes: reject absurd counts before allocating.
  if (n > r.remaining() / 56) throw FileError(path, "pair count exceeds the file size");
  file.pairs.resize(n);
  for (FramePair& p : file.pairs) {
    p.i = r.Get<int32_t>();
    p.j = r.Get<int32_t>();
    p.kind = KindFromCode(path, r.Get<uint32_t>());
    p.matches = r.Get<int32_t>();
    p.j_from_i.theta = r.Get<double>();
    p.j_from_i.t.x() = r.Get<double>();
    p.j_from_i.t.y() = r.Get<double>();
    p.rms = r.Get<double>();
    const uint32_t m = r.Get<uint32_t>();
    if (m > r.remaining() / 16) throw FileError(path, "correspondence count exceeds the file size");
    p.correspondences.resize(m);
    for (Correspondence& c : p.correspondences) {
      c.in_i.x() = r.Get<float>();
      c.in_i.y() = r.Get<float>();
      c.in_j.x() = r.Get<float>();
      c.in_j.y() = r.Get<float>();
    }
    if (p.i == p.j) throw FileError(path, "pair of frame " + std::to_string(p.i) + " with itself");
  }
  if (n_unmatched > r.remaining() / 4 || n_failed > r.remaining() / 8 || n_overruled > r.remaining() / 8)
    throw FileError(path, "frame list exceeds the file size");
  file.unmatched.resize(n_unmatched);
  for (FrameId& f : file.unmatched) f = r.Get<int32_t>();
  file.failed_candidates.resize(n_failed);
  file.overruled.resize(n_overruled);
  for (auto* list : {&file.failed_candidates, &file.overruled}) {
    for (auto& c : *list) {
      c.first = r.Get<int32_t>();
      c.second = r.Get<int32_t>();
    }
  }
  if (r.remaining() != 0) throw FileError(path, "trailing bytes after the pairs");
  return file;
}


}  // namespace mgps
