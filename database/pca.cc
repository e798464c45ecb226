#include "database/pca.h"

#include <cmath>
#include <cstdlib>
#include <iostream>
#include <mutex>

#include <opencv2/core/utility.hpp>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/parallel.h"
#include "database/sampling.h"
#include "datasets/capture.h"

#ifndef MGPS_SOURCE_DIR
#define MGPS_SOURCE_DIR "."
#endif

namespace mgps {
namespace {

constexpr char kPcaMagic[8] = {'M', 'G', 'P', 'S', 'P', 'C', 'A', 'B'};
constexpr uint32_t kPcaVersion = 1;

}  // namespace

cv::Mat PcaBasis::Project(const cv::Mat& descriptors, int k) const {
  CV_Assert(k >= 1 && k <= max_dims());
  CV_Assert(descriptors.type() == CV_32F && descriptors.cols == input_dim());
  if (descriptors.rows == 0) return cv::Mat(0, k, CV_32F);
  cv::Mat centred = descriptors - cv::repeat(mean, descriptors.rows, 1);
  cv::Mat out;
  cv::gemm(centred, components.rowRange(0, k), 1.0, cv::noArray(), 0.0, out, cv::GEMM_2_T);
  return out;
}

PcaBasis PcaBasis::Truncated(int k) const {
  CV_Assert(k >= 1 && k <= max_dims());
  PcaBasis b = *this;
  b.components = components.rowRange(0, k).clone();
  b.eigenvalues.resize(k);
  return b;
}

PcaBasis TrainPca(const cv::Mat& samples, int components) {
  CV_Assert(samples.type() == CV_32F && samples.rows >= 2);
  const int d = samples.cols;
  if (components <= 0 || components > d) components = d;
  cv::Mat data;
  samples.convertTo(data, CV_64F);
  cv::PCA pca(data, cv::noArray(), cv::PCA::DATA_AS_ROW, components);
  PcaBasis b;
  pca.mean.convertTo(b.mean, CV_32F);
  pca.eigenvectors.convertTo(b.components, CV_32F);
  // A sign convention per component (largest entry positive) so that retraining is stable.
  for (int r = 0; r < b.components.rows; ++r) {
    cv::Mat row = b.components.row(r);
    double lo, hi;
    cv::minMaxLoc(row, &lo, &hi);
    if (-lo > hi) row *= -1.0;
  }
  b.eigenvalues.resize(b.components.rows);
  for (int r = 0; r < b.components.rows; ++r)
    b.eigenvalues[r] = static_cast<float>(pca.eigenvalues.at<double>(r));
  b.samples = static_cast<uint64_t>(samples.rows);
  return b;
}

void WritePcaBasis(const std::string& path, const PcaBasis& basis) {
  CV_Assert(basis.mean.type() == CV_32F && basis.components.type() == CV_32F);
  const uint32_t d = static_cast<uint32_t>(basis.input_dim());
  const uint32_t k = static_cast<uint32_t>(basis.max_dims());
  ByteWriter w;
  w.Put<uint32_t>(d);
  w.Put<uint32_t>(k);
  w.Put<uint64_t>(basis.samples);
  w.Put<uint32_t>(static_cast<uint32_t>(basis.description.size()));
  w.PutBytes(basis.description.data(), basis.description.size());
  w.PutBytes(basis.mean.ptr<float>(), d * sizeof(float));
  for (uint32_t i = 0; i < k; ++i) w.Put<float>(i < basis.eigenvalues.size() ? basis.eigenvalues[i] : 0.0f);
  for (uint32_t r = 0; r < k; ++r)
    w.PutBytes(basis.components.ptr<float>(static_cast<int>(r)), d * sizeof(float));
  WriteBinaryFile(path, kPcaMagic, kPcaVersion, w.bytes());
}

namespace {
// Largest mean value or eigenvalue a basis may hold (unit SIFT descriptors have values <= 1).
constexpr float kMaxPcaValue = 1e6f;
}  // namespace

PcaBasis ReadPcaBasis(const std::string& path) {
  const std::string payload = ReadBinaryFile(path, kPcaMagic, kPcaVersion, kPcaVersion);
  ByteReader r(path, payload.data(), payload.size());
  const uint32_t d = r.Get<uint32_t>();
  const uint32_t k = r.Get<uint32_t>();
  if (d == 0 || d > 4096) throw FileError(path, "bad descriptor dimension " + std::to_string(d));
  if (k == 0 || k > d)
    throw FileError(path, "bad component count " + std::to_string(k) + " for dimension " + std::to_string(d));
  PcaBasis b;
  b.samples = r.Get<uint64_t>();
  const uint32_t len = r.Get<uint32_t>();
  if (len > r.remaining()) throw FileError(path, "truncated description");
  b.description.resize(len);
  r.GetBytes(&b.description[0], len);
  const size_t need = (size_t(d) + k + size_t(k) * d) * sizeof(float);
  if (r.remaining() != need)
    throw FileError(path, "payload holds " + std::to_string(r.remaining()) + " bytes of values, expected " +
                              std::to_string(need));
  b.mean = cv::Mat(1, static_cast<int>(d), CV_32F);
  r.GetBytes(b.mean.ptr<float>(), d * sizeof(float));
  b.eigenvalues.resize(k);
  r.GetBytes(b.eigenvalues.data(), k * sizeof(float));
  b.components = cv::Mat(static_cast<int>(k), static_cast<int>(d), CV_32F);
  r.GetBytes(b.components.ptr<float>(), size_t(k) * d * sizeof(float));
  // A valid checksum says only that the bytes are the writer's: the values must be too.
  if (!cv::checkRange(b.mean, true, nullptr, -kMaxPcaValue, kMaxPcaValue) || !cv::checkRange(b.components))
    throw FileError(path, "basis holds non-finite values or a mean beyond " + std::to_string(int(kMaxPcaValue)));
  for (uint32_t i = 0; i < k; ++i) {
    const float e = b.eigenvalues[i];
    if (!std::isfinite(e) || e < -1e-6f || e > kMaxPcaValue)
      throw FileError(path, "eigenvalue " + std::to_string(i) + " is " + std::to_string(e) + " (must be finite, >= 0)");
    const double norm = cv::norm(b.components.row(static_cast<int>(i)));
    if (std::abs(norm - 1.0) > 1e-3)
      throw FileError(path, "component " + std::to_string(i) + " has norm " + std::to_string(norm) + " (must be a unit vector)");
  }
  return b;
}

std::string UniversalBasisPath() {
  if (const char* env = std::getenv("MGPS_UNIVERSAL_BASIS")) {
    if (*env) return env;
  }
  return std::string(MGPS_SOURCE_DIR) + "/database/data/universal.pca";
}

bool PcaStageOptions::Check() const {
  auto fail = [](const char* what) {
    std::cerr << "pca: " << what << "\n";
    return false;
  };
  if (captures.empty()) return fail("give at least one capture (--captures A,B,...)");
  if (frames_per_capture < 0) return fail("frames_per_capture must be >= 0");
  if (features_per_frame < 0) return fail("features_per_frame must be >= 0");
  if (components < 0 || components > 128) return fail("components must be in [0, 128]");
  if (threads < 0) return fail("threads must be >= 0");
  return sift.Check();
}

PcaStageSummary RunPcaStage(const PcaStageOptions& options, const StageProgress& stage_progress) {
  if (!options.Check()) throw UsageError("pca: invalid options (see message above)");
  const ProgressCallback progress = stage_progress.Loop("frames");
  if (!options.out.empty()) {
    std::vector<std::string> inputs;
    for (const std::string& c : options.captures)
      for (const std::string& f : CaptureIndexFiles(c)) inputs.push_back(f);
    RefuseOutputIsInput(options.out, inputs, "pca");
  }
  struct Job {
    const Capture* capture;
    const FrameRecord* frame;
    uint64_t seed;
  };
  std::vector<Capture> captures;
  for (const std::string& dir : options.captures) captures.push_back(ReadCapture(dir));
  std::vector<Job> jobs;
  for (size_t c = 0; c < captures.size(); ++c) {
    const int n = static_cast<int>(captures[c].frames.size());
    std::vector<int> picks;
    if (options.frames_per_capture <= 0 || options.frames_per_capture >= n) {
      for (int i = 0; i < n; ++i) picks.push_back(i);
    } else {
      // Evenly spread over the capture, so every part of the ground contributes.
      for (int i = 0; i < options.frames_per_capture; ++i)
        picks.push_back(static_cast<int>((i + 0.5) * n / options.frames_per_capture));
    }
    for (int i : picks) jobs.push_back({&captures[c], &captures[c].frames[i], ItemSeed(options.seed, c * 1000003ull + i)});
  }
  std::vector<cv::Mat> rows(jobs.size());
  std::mutex mutex;
  size_t done = 0;
  {
    const SingleThreadedOpenCv cv_threads;
    ParallelFor(jobs.size(), options.threads, [&](size_t i) {
      const Job& job = jobs[i];
      const FeatureSet f = ExtractFrameFeatures(job.capture->ImagePath(*job.frame),
                                                job.capture->info.camera, options.sift);
      const std::vector<int> keep = SampleIndices(static_cast<int>(f.size()), options.features_per_frame, job.seed);
      cv::Mat m(static_cast<int>(keep.size()), f.dim(), CV_32F);
      for (size_t r = 0; r < keep.size(); ++r) f.descriptors.row(keep[r]).copyTo(m.row(static_cast<int>(r)));
      rows[i] = m;
      std::lock_guard<std::mutex> lock(mutex);
      ++done;
      if (progress) progress(done, jobs.size());
    });
  }
  cv::Mat all;
  for (const cv::Mat& m : rows)
    if (!m.empty()) all.push_back(m);
  if (all.rows < 2 * std::max(options.components, 16))
    throw FileError(options.captures.front(),
                    "too few descriptors for PCA (" + std::to_string(all.rows) + " sampled)");
  PcaBasis basis = TrainPca(all, options.components);
  std::string description;
  for (const Capture& c : captures)
    description += (description.empty() ? "" : ", ") + c.info.texture + " (" + c.info.name + ")";
  basis.description = description;
  PcaStageSummary summary;
  summary.frames = jobs.size();
  summary.samples = static_cast<size_t>(all.rows);
  // Total variance: trace of the covariance (the sum of all D eigenvalues).
  cv::Mat centred = all - cv::repeat(basis.mean, all.rows, 1);
  const double total = cv::sum(centred.mul(centred))[0] / all.rows;
  double s8 = 0, s16 = 0;
  for (int i = 0; i < static_cast<int>(basis.eigenvalues.size()); ++i) {
    if (i < 8) s8 += basis.eigenvalues[i];
    if (i < 16) s16 += basis.eigenvalues[i];
  }
  summary.variance_8 = total > 0 ? s8 / total : 0;
  summary.variance_16 = total > 0 ? s16 / total : 0;
  if (!options.out.empty()) WritePcaBasis(options.out, basis);
  summary.basis = std::move(basis);
  return summary;
}

}  // namespace mgps
