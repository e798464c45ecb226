// Localization speed on a fixed synthetic set, a Google Benchmark program:
//   build/mgps_locate_bench [--data=DIR] [--leaves=N] [--leaf-size=N] [--max-features=N]
//   [--keypoint-grid=N] [--own-downscale=X] [--octaves=N] [benchmark flags]
// At start it renders (or, with --data=DIR holding them, reuses) with the project's synthetic
// generator: a 1 m x 1 m asphalt map (1280x1024 frames, seed 7, 90 frames), 20 test frames of
// another day over it, and 20 frames of other asphalt (seed 8) whose features fill the reduced
// 20 m^2 map. One thread (OpenCV's too).
//
// Maps, both from the truth poses (no mapping):
//   1m2:  the 90 map frames, with the repeat check, as `mgps build-db --poses truth` builds it;
//   20m2: the same 90 frames plus 19 blocks of 1 m^2 laid out like them (a 5 m x 4 m map), whose
//         frames carry the features of the 20 other-asphalt frames in turn, each descriptor
//         with a little noise (0.02 per SIFT component before normalisation) so that no two are
//         equal; no repeat check. Real descriptors of the same texture family are the hardest
//         distractors for the search and the verdict alike.
// Profiles:
//   paper:  the default SIFT (downscale 0.5, every keypoint) and the exact search;
//   fast:   SIFT at downscale 0.25 (OpenCV's upsampled first octave then works at the 0.5
//           frame's resolution, so it is the 0.5 pyramid without its upsampled octave), the 400
//           strongest keypoints spread over a 4 x 4 grid, the search bounded to 32 leaves of 32;
//   own:    the fast profile on mgps's own scale space (SiftOptions::first_octave 0) at downscale
//           0.5: the same first-octave resolution from the frame's own pixels, no upsampling,
//           only the kept keypoints oriented and described.
// Each map and profile gets its own database (the map's features extracted with the profile's
// SIFT). Reported per benchmark:
//   Locate/MAP/PROFILE: time per query (features .. verdict, image in memory), queries per
//     second, success (correct: localized within 30 px and 1.5 deg of the truth), wrong (localized
//     elsewhere), the mean per-step times in ms, database bytes per map image;
//   Search/MAP/PROFILE: the search alone on the projected query features, recall@1 (the first
//     neighbour is at the exact first neighbour's distance) and recall@8 (share of the exact 8
//     nearest found) against the exact search; Search/MAP/PROFILE-floats: the same bounded search
//     over the floats instead of the uint8 codes (LocateSearchOptions::codes false).
#include <sys/resource.h>
#if defined(__GLIBC__)
#include <malloc.h>
#endif

#include <algorithm>
#include <filesystem>
#include <functional>
#include <iostream>
#include <map>
#include <memory>
#include <random>
#include <string>
#include <utility>

#include <benchmark/benchmark.h>
#include <opencv2/core.hpp>

#include "core/image_io.h"
#include "database/localizer.h"
#include "database/map_database.h"
#include "database/pca.h"
#include "database/repeats.h"
#include "database/stages.h"
#include "datasets/capture.h"
#include "core/pose_error.h"
#include "mapping/feature_stage.h"
#include "simulation/synth.h"

namespace mgps {
namespace {

namespace fs = std::filesystem;

struct Profile {
  std::string name;
  SiftOptions sift;
  int search_leaves = 0;
  int leaf_size = LocateOptions().search.kdtree_leaf_size;
};

Profile PaperProfile() { return {"paper", SiftOptions(), 0}; }

// The fast profile's search budget (--leaves=N overrides it, to measure recall against it).
int g_fast_leaves = 32;
// Points per leaf of the fast profile's kd-trees (--leaf-size=N overrides it).
int g_leaf_size = 32;

// The fast profile's keypoints (--max-features=N, --keypoint-grid=N override them).
int g_fast_max_features = 400;
int g_fast_grid = 4;

Profile FastProfile() {
  Profile p{"fast", SiftOptions(), g_fast_leaves, g_leaf_size};
  p.sift.downscale = 0.25;
  p.sift.max_features = g_fast_max_features;
  p.sift.keypoint_grid = g_fast_grid;
  return p;
}

// The own profile's octaves (--octaves=N overrides it; 0 = all).
int g_own_octaves = 0;
// The own profile's SIFT scale (--own-downscale=X overrides it).
double g_own_downscale = 0.5;

// The fast profile on mgps's own scale space: SIFT at downscale 0.5 with no upsampled octave
// (first_octave 0: the same first-octave resolution as the fast profile's, from the frame's own
// pixels), the keypoints chosen before they are oriented and described.
Profile OwnProfile() {
  Profile p = FastProfile();
  p.name = "own";
  p.sift.downscale = g_own_downscale;
  p.sift.first_octave = 0;
  p.sift.octaves = g_own_octaves;
  return p;
}

struct Query {
  cv::Mat gray;
  Sim2 truth;
};

// A map database with its localizer and the projected features of the queries.
struct BenchMap {
  MapDatabase db;
  std::unique_ptr<Localizer> localizer;
  std::unique_ptr<Localizer> exact;   // the same, exact search (for recall)
  std::unique_ptr<Localizer> floats;  // the same bounded search over the floats, not the codes
  std::vector<FeatureSet> query_features;
  std::vector<cv::Mat> query_projected;
  double bytes_per_image = 0;
};

class BenchSet {
 public:
  explicit BenchSet(const std::string& dir) : dir_(dir) {
    map_ = Generate("map", "database", 7, 1.0, 1.0, 0);
    test_ = Generate("test", "test", 7, 1.0, 1.0, 20);
    other_ = Generate("other", "database", 8, 0.5, 0.5, 0);
    for (const FrameRecord& f : test_.frames)
      queries_.push_back({ReadGrayImage(test_.ImagePath(f)),
                          Sim2(f.truth_scale, f.truth_map_from_frame.theta, f.truth_map_from_frame.t)});
    basis_ = ReadPcaBasis(UniversalBasisPath());
  }

  const std::vector<Query>& queries() const { return queries_; }
  const CameraModel& camera() const { return test_.info.camera; }

  BenchMap& Get(const std::string& map, const Profile& profile) {
    const std::string key = map + "/" + profile.name;
    auto it = maps_.find(key);
    if (it != maps_.end()) return *it->second;
    auto out = std::make_unique<BenchMap>();
    Build(map == "20m2", profile, out.get());
    return *(maps_[key] = std::move(out));
  }

 private:
  Capture Generate(const std::string& name, const std::string& session, uint64_t seed, double w, double h,
                   int test_frames) {
    const std::string out = (fs::path(dir_) / name).string();
    if (HoldsCapture(out)) return ReadCapture(out);
    std::cerr << "locate_bench: rendering " << out << "\n";
    SynthOptions o;
    o.texture = "asphalt";
    o.seed = seed;
    o.area_width_m = w;
    o.area_height_m = h;
    o.session = session;
    if (test_frames > 0) o.test.frames = test_frames;
    o.threads = 0;
    GenerateCapture(o, out);
    return ReadCapture(out);
  }

  std::vector<FeatureSet> Features(const Capture& c, const SiftOptions& sift) {
    std::vector<FeatureSet> out;
    for (const FrameRecord& f : c.frames) out.push_back(ExtractFrameFeatures(c.ImagePath(f), c.info.camera, sift));
    return out;
  }

  void Build(bool big, const Profile& profile, BenchMap* m) {
    std::cerr << "locate_bench: building the " << (big ? "20m2" : "1m2") << " map, profile " << profile.name << "\n";
    auto& real = features_[profile.name + "/map"];
    if (real.empty()) real = Features(map_, profile.sift);
    auto& other = features_[profile.name + "/other"];
    if (big && other.empty()) other = Features(other_, profile.sift);
    std::vector<DatabaseSource> sources;
    for (const FrameRecord& f : map_.frames)
      sources.push_back({f.file, Sim2(f.truth_scale, f.truth_map_from_frame.theta, f.truth_map_from_frame.t)});
    const size_t n_real = sources.size();
    if (big) {
      // 19 more 1 m blocks of a 5 x 4 block layout, each laid out like the real map.
      const double block_px = 1000.0 / map_.info.camera.mm_per_px;
      for (int b = 1; b < 20; ++b)
        for (size_t i = 0; i < n_real; ++i) {
          Sim2 pose = sources[i].map_from_frame;
          pose.t += Eigen::Vector2d((b % 5) * block_px, (b / 5) * block_px);
          sources.push_back({"other/" + std::to_string(b) + "/" + std::to_string(i), pose});
        }
    }
    const FeatureLoader load = [&](size_t i) {
      if (i < n_real) return real[i];
      FeatureSet f = other[(i - n_real) % other.size()];
      f.descriptors = f.descriptors.clone();
      std::mt19937_64 rng(i);
      std::normal_distribution<float> noise(0.0f, 0.02f);
      for (int r = 0; r < f.descriptors.rows; ++r) {
        cv::Mat row = f.descriptors.row(r);
        for (int c = 0; c < row.cols; ++c) row.at<float>(0, c) = std::max(0.0f, row.at<float>(0, c) + noise(rng));
        cv::normalize(row, row);
      }
      return f;
    };
    BuildDbOptions bo;
    bo.sift = profile.sift;
    bo.threads = 0;
    m->db = BuildMapDatabase(sources, load, basis_, bo);
    m->db.frame_width = map_.info.camera.width;
    m->db.frame_height = map_.info.camera.height;
    m->db.mm_per_px = map_.info.camera.mm_per_px;
    m->db.source = "truth";
    if (!big) {
      RepeatCheckOptions ro;
      ro.locate.sift = profile.sift;
      ro.locate.search.leaves = profile.search_leaves;
      ro.locate.search.kdtree_leaf_size = profile.leaf_size;
      MarkRepeats(&m->db, load, ro);
    }
    const std::string file = (fs::path(dir_) / ("bench_" + profile.name + (big ? "_20m2" : "_1m2") + ".mgpsdb")).string();
    WriteMapDatabase(file, m->db);
    m->bytes_per_image = static_cast<double>(fs::file_size(file)) / m->db.images.size();
    LocateOptions lo;
    lo.search.kdtree_leaf_size = profile.leaf_size;
    lo.sift = profile.sift;
    lo.search.leaves = profile.search_leaves;
    m->localizer = std::make_unique<Localizer>(m->db, lo);
    lo.search.codes = false;
    m->floats = std::make_unique<Localizer>(m->db, lo);
    lo.search.codes = true;
    lo.search.leaves = 0;
    m->exact = std::make_unique<Localizer>(m->db, lo);
    for (const Query& q : queries_) {
      FeatureSet f = ExtractSift(q.gray, profile.sift);
      for (Keypoint& k : f.keypoints) {
        const Eigen::Vector2d p = camera().Undistort(Eigen::Vector2d(k.x, k.y));
        k.x = static_cast<float>(p.x());
        k.y = static_cast<float>(p.y());
      }
      m->query_projected.push_back(m->localizer->Project(f));
      m->query_features.push_back(std::move(f));
    }
  }

  std::string dir_;
  Capture map_, test_, other_;
  std::vector<Query> queries_;
  PcaBasis basis_;
  std::map<std::string, std::vector<FeatureSet>> features_;
  std::map<std::string, std::unique_ptr<BenchMap>> maps_;
};

BenchSet* g_set = nullptr;

void BM_Locate(benchmark::State& state, const std::string& map, const Profile& profile) {
  BenchMap& m = g_set->Get(map, profile);
  const std::vector<Query>& qs = g_set->queries();
  LocateTimings sum;
  std::vector<int> verdict(qs.size(), -1);  // 1 correct, 0 not localized, 2 wrong
  size_t i = 0, runs = 0;
  for (auto _ : state) {
    const size_t q = i++ % qs.size();
    const LocateResult r = m.localizer->LocateFrame(qs[q].gray, &g_set->camera());
    benchmark::DoNotOptimize(r.inliers);
    sum.features += r.timings.features;
    sum.projection += r.timings.projection;
    sum.search += r.timings.search;
    sum.voting += r.timings.voting;
    sum.ransac += r.timings.ransac;
    sum.total += r.timings.total;
    ++runs;
    if (r.localized) {
      const PoseError e =
          ComputePoseError(r.map_from_frame, qs[q].truth, FrameCentre(qs[q].gray.cols, qs[q].gray.rows));
      verdict[q] = CorrectPoseThresholds().IsCorrect(e) ? 1 : 2;
    } else {
      verdict[q] = 0;
    }
  }
  int seen = 0, correct = 0, wrong = 0;
  for (int v : verdict) {
    seen += v >= 0;
    correct += v == 1;
    wrong += v == 2;
  }
  state.SetItemsProcessed(static_cast<int64_t>(runs));
  const double per = runs ? 1e3 / runs : 0;
  state.counters["success"] = seen ? static_cast<double>(correct) / seen : 0;
  state.counters["wrong"] = wrong;
  state.counters["queries"] = seen;
  state.counters["features_ms"] = sum.features * per;
  state.counters["projection_ms"] = sum.projection * per;
  state.counters["search_ms"] = sum.search * per;
  state.counters["voting_ms"] = sum.voting * per;
  state.counters["ransac_ms"] = sum.ransac * per;
  state.counters["total_ms"] = sum.total * per;
  state.counters["db_bytes_per_image"] = m.bytes_per_image;
  state.counters["map_features"] = static_cast<double>(m.db.features.size());
}

void BM_Search(benchmark::State& state, const std::string& map, const Profile& profile, bool floats) {
  BenchMap& m = g_set->Get(map, profile);
  const Localizer& searcher = floats ? *m.floats : *m.localizer;
  // Recall against the exact search, over every query feature.
  double hit1 = 0, hit8 = 0, n1 = 0, n8 = 0;
  for (size_t q = 0; q < m.query_features.size(); ++q) {
    const std::vector<MapMatch> got = searcher.Search(m.query_features[q], m.query_projected[q]);
    const std::vector<MapMatch> want = m.exact->Search(m.query_features[q], m.query_projected[q]);
    std::map<int, std::vector<MapMatch>> g, w;
    for (const MapMatch& x : got) g[x.query].push_back(x);
    for (const MapMatch& x : want) w[x.query].push_back(x);
    for (const auto& [query, exact] : w) {
      const std::vector<MapMatch>& found = g[query];
      n1 += 1;
      hit1 += !found.empty() && found[0].distance <= exact[0].distance;
      for (const MapMatch& e : exact) {
        n8 += 1;
        for (const MapMatch& f : found) {
          if (f.db == e.db) {
            hit8 += 1;
            break;
          }
        }
      }
    }
  }
  size_t i = 0, features = 0;
  for (auto _ : state) {
    const size_t q = i++ % m.query_features.size();
    const std::vector<MapMatch> r = searcher.Search(m.query_features[q], m.query_projected[q]);
    benchmark::DoNotOptimize(r.data());
    features += m.query_features[q].size();
  }
  state.SetItemsProcessed(static_cast<int64_t>(i));
  state.counters["recall1"] = n1 ? hit1 / n1 : 0;
  state.counters["recall8"] = n8 ? hit8 / n8 : 0;
  state.counters["query_features"] = i ? static_cast<double>(features) / i : 0;
  state.counters["map_features"] = static_cast<double>(m.db.features.size());
}

}  // namespace
}  // namespace mgps

int main(int argc, char** argv) {
  std::string data;
  // The benchmark's own --NAME=VALUE flags; every other argument goes to Google Benchmark.
  const std::pair<std::string, std::function<void(const std::string&)>> flags[] = {
      {"--data=", [&data](const std::string& v) { data = v; }},
      {"--max-features=", [](const std::string& v) { mgps::g_fast_max_features = std::stoi(v); }},
      {"--keypoint-grid=", [](const std::string& v) { mgps::g_fast_grid = std::stoi(v); }},
      {"--leaf-size=", [](const std::string& v) { mgps::g_leaf_size = std::stoi(v); }},
      {"--own-downscale=", [](const std::string& v) { mgps::g_own_downscale = std::stod(v); }},
      {"--octaves=", [](const std::string& v) { mgps::g_own_octaves = std::stoi(v); }},
      {"--leaves=", [](const std::string& v) { mgps::g_fast_leaves = std::stoi(v); }}};
  std::vector<char*> rest;
  for (int i = 0; i < argc; ++i) {
    const std::string a = argv[i];
    const auto flag = std::find_if(std::begin(flags), std::end(flags),
                                   [&a](const auto& f) { return a.rfind(f.first, 0) == 0; });
    if (flag != std::end(flags)) {
      flag->second(a.substr(flag->first.size()));
    } else {
      rest.push_back(argv[i]);
    }
  }
  if (data.empty()) data = (std::filesystem::temp_directory_path() / "mgps_locate_bench").string();
  int n = static_cast<int>(rest.size());
  benchmark::Initialize(&n, rest.data());
  cv::setNumThreads(1);
#if defined(__GLIBC__)
  // A query's buffers (its scale space, about 15 MB) come from the heap and are reused, as in
  // the mgps program. Left to glibc's adaptive thresholds, the state the multi-threaded database
  // build leaves behind gave the 1 m^2 row fresh pages for every query (page faults: 26 against
  // 14 ms of SIFT per query, the same queries as the 20 m^2 row).
  mallopt(M_MMAP_THRESHOLD, 64 << 20);
  mallopt(M_TRIM_THRESHOLD, 256 << 20);
#endif
  mgps::BenchSet set(data);
  mgps::g_set = &set;
  const int queries = static_cast<int>(set.queries().size());
  for (const std::string map : {"1m2", "20m2"})
    for (const mgps::Profile& p : {mgps::PaperProfile(), mgps::FastProfile(), mgps::OwnProfile()}) {
      benchmark::RegisterBenchmark(("Search/" + map + "/" + p.name).c_str(), mgps::BM_Search, map, p, false)
          ->Unit(benchmark::kMillisecond);
      if (p.search_leaves > 0)
        benchmark::RegisterBenchmark(("Search/" + map + "/" + p.name + "-floats").c_str(), mgps::BM_Search, map, p, true)
            ->Unit(benchmark::kMillisecond);
      benchmark::RegisterBenchmark(("Locate/" + map + "/" + p.name).c_str(), mgps::BM_Locate, map, p)
          ->Unit(benchmark::kMillisecond)
          ->Iterations(queries);
    }
  benchmark::RunSpecifiedBenchmarks();
  struct rusage ru;
  getrusage(RUSAGE_SELF, &ru);
  std::cout << "peak RSS " << ru.ru_maxrss / 1024.0 << " MiB\n";
  benchmark::Shutdown();
  return 0;
}
