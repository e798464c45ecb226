// Helpers shared by the test suites: running the mgps program and per-process temporary folders.
#pragma once

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "core/error.h"
#include "core/progress.h"

namespace mgps::testing {

// The mgps program under test: $MGPS_BIN (set by ctest), else the build folder's.
// A stage's progress as the stage reported it: per loop label, the calls and the last
// (done, total), in the order the loops first reported.
class RecordingProgress : public StageProgress {
 public:
  struct Loop_ {
    std::string label;
    size_t calls = 0;
    size_t done = 0;
    size_t total = 0;
  };
  ProgressCallback Loop(const std::string& label) const override {
    return [this, label](size_t done, size_t total) {
      std::lock_guard<std::mutex> lock(mutex_);
      auto it = std::find_if(loops_.begin(), loops_.end(), [&](const Loop_& l) { return l.label == label; });
      if (it == loops_.end()) it = loops_.insert(loops_.end(), Loop_{label});
      ++it->calls;
      it->done = std::max(it->done, done);
      it->total = total;
    };
  }
  std::vector<std::string> labels() const {
    std::vector<std::string> out;
    for (const Loop_& l : loops_) out.push_back(l.label);
    return out;
  }
  const Loop_* Find(const std::string& label) const {
    for (const Loop_& l : loops_)
      if (l.label == label) return &l;
    return nullptr;
  }

 private:
  mutable std::mutex mutex_;
  mutable std::vector<Loop_> loops_;
};

// The options of a stage over one capture with its capture and work folders set.
template <typename Options>
Options InFolders(Options options, const std::string& capture, const std::string& work) {
  options.capture = capture;
  options.work = work;
  return options;
}

// The chunk rule of a stage that runs as chunks of `frames` with a merge (match, loops): valid
// `options` stay valid with a chunk count only when they name a chunk or the merge, not both.
template <typename Options>
void ExpectAChunkOrTheMerge(Options options) {
  EXPECT_TRUE(options.Check());
  options.frames = {4, -1};
  EXPECT_FALSE(options.Check());  // neither a chunk nor the merge
  options.merge = true;
  EXPECT_TRUE(options.Check());
  options.frames = {4, 1};
  EXPECT_FALSE(options.Check());  // a chunk and the merge
  options.merge = false;
  EXPECT_TRUE(options.Check());
  options.frames = {4, 4};
  EXPECT_FALSE(options.Check());  // a chunk out of range
}

inline std::string MgpsBinary() {
  if (const char* env = std::getenv("MGPS_BIN")) return env;
  return std::string(MGPS_BINARY_DIR) + "/mgps";
}

struct RunResult {
  int exit_code;
  std::string output;  // stdout and stderr together
};

// Runs `mgps ARGS` and collects its exit code and output.
inline RunResult RunMgps(const std::string& args) {
  const std::string cmd = MgpsBinary() + " " + args + " 2>&1";
  FILE* pipe = popen(cmd.c_str(), "r");
  std::string out;
  std::array<char, 512> buf;
  while (pipe && fgets(buf.data(), buf.size(), pipe)) out += buf.data();
  const int status = pipe ? pclose(pipe) : -1;
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, out};
}

// A path in the temporary folder named after `name` and this process (mgps_NAME_PID: ctest runs
// tests in parallel), with nothing there (what an earlier run left is removed).
inline std::filesystem::path FreshTempPath(const std::string& name) {
  const std::filesystem::path path =
      std::filesystem::temp_directory_path() / ("mgps_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(path);
  return path;
}

// A fresh empty temporary folder at FreshTempPath(name).
inline std::filesystem::path FreshTempDir(const std::string& name) {
  const std::filesystem::path dir = FreshTempPath(name);
  std::filesystem::create_directories(dir);
  return dir;
}

// The message of the FileError f() throws ("" when it throws none).
inline std::string ErrorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const FileError& e) {
    return e.what();
  }
  return "";
}

// Expects read() to throw a FileError whose message names `path` and contains `what`; a read
// that throws none fails the test.
inline void ExpectRejected(const std::function<void()>& read, const std::string& path, const std::string& what) {
  try {
    read();
    ADD_FAILURE() << "accepted " << path;
  } catch (const FileError& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find(path), std::string::npos) << message;
    EXPECT_NE(message.find(what), std::string::npos) << message;
  }
}

// A bad file's text and a part of the message that rejects it.
using RejectedTexts = std::vector<std::pair<std::string, std::string>>;

// For each case: writes its text to `path` and expects read() to reject it (ExpectRejected).
inline void ExpectEachRejected(const RejectedTexts& cases, const std::string& path,
                               const std::function<void()>& read) {
  for (const auto& [text, what] : cases) {
    SCOPED_TRACE(text);
    { std::ofstream(path, std::ios::binary) << text; }
    ExpectRejected(read, path, what);
  }
}

// A test with an empty folder of its own: made before each test (mgps_SUITE_TEST_PID in the
// temporary folder) and removed after it. A suite that needs nothing more names it as its
// fixture (`using MySuite = ::mgps::testing::TempDirTest;`).
class TempDirTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const ::testing::TestInfo* test = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = FreshTempDir(std::string(test->test_suite_name()) + "_" + test->name());
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  // DIR/name.
  std::string Path(const std::string& name) const { return (dir_ / name).string(); }

  std::filesystem::path dir_;
};

}  // namespace mgps::testing
