// Helpers shared by the test suites: running the mgps program and per-process temporary folders.
#pragma once

#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

namespace mgps::testing {

// The mgps program under test: $MGPS_BIN (set by ctest), else the build folder's.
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

// A fresh temporary folder named after `name` and this process (ctest runs tests in parallel).
inline std::filesystem::path FreshTempDir(const std::string& name) {
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("mgps_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

}  // namespace mgps::testing
