// Errors for bad input: every message names the file (or the option) and the problem.
#pragma once

#include <stdexcept>
#include <string>

namespace mgps {

// Bad data in a file: "PATH: problem". Thrown by readers and stages; caught in main.
class FileError : public std::runtime_error {
 public:
  FileError(const std::string& path, const std::string& problem);
  const std::string& path() const { return path_; }
  // The problem alone, without the path.
  const std::string& problem() const { return problem_; }

 private:
  std::string path_;
  std::string problem_;
};

// Bad command line or options that fail Check(); the message says which option and why.
class UsageError : public std::runtime_error {
 public:
  explicit UsageError(const std::string& what) : std::runtime_error(what) {}
};

}  // namespace mgps
