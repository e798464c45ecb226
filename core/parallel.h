// A parallel loop over independent items (frames) on a fixed number of threads.
#pragma once

#include <algorithm>
#include <atomic>
#include <cstddef>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

#include <opencv2/core/utility.hpp>

namespace mgps {

// Threads to use for `requested` (0 = all hardware threads).
inline int ResolveThreads(int requested) {
  if (requested > 0) return requested;
  return std::max(1u, std::thread::hardware_concurrency());
}

// Calls fn(i) for i in [0, n) on `threads` threads, items handed out one at a time. The first
// exception thrown by any call is rethrown here after all threads stop.
template <typename Fn>
void ParallelFor(size_t n, int threads, Fn&& fn) {
  threads = std::min<int>(ResolveThreads(threads), static_cast<int>(std::max<size_t>(n, 1)));
  if (threads <= 1) {
    for (size_t i = 0; i < n; ++i) fn(i);
    return;
  }
  std::atomic<size_t> next{0};
  std::atomic<bool> failed{false};
  std::exception_ptr error;
  std::mutex error_mutex;
  auto worker = [&]() {
    while (!failed) {
      const size_t i = next++;
      if (i >= n) break;
      try {
        fn(i);
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
        failed = true;
      }
    }
  };
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t) pool.emplace_back(worker);
  for (auto& th : pool) th.join();
  if (error) std::rethrow_exception(error);
}

// ParallelFor that calls progress(done, n) after each finished item, when progress is set (done
// counts the items finished so far, whatever their order).
template <typename ProgressFn, typename Fn>
void ParallelForWithProgress(size_t n, int threads, const ProgressFn& progress, Fn&& fn) {
  std::atomic<size_t> done{0};
  ParallelFor(n, threads, [&](size_t i) {
    fn(i);
    const size_t d = ++done;
    if (progress) progress(d, n);
  });
}

// While it lives, OpenCV runs single-threaded: a loop that parallelizes over frames itself would
// only have OpenCV's threads compete with its own. Restores the previous count on destruction,
// also when the loop throws.
class SingleThreadedOpenCv {
 public:
  SingleThreadedOpenCv() : saved_(cv::getNumThreads()) { cv::setNumThreads(1); }
  ~SingleThreadedOpenCv() { cv::setNumThreads(saved_); }
  SingleThreadedOpenCv(const SingleThreadedOpenCv&) = delete;
  SingleThreadedOpenCv& operator=(const SingleThreadedOpenCv&) = delete;

 private:
  int saved_;
};

}  // namespace mgps
