// Command-line parsing for stage programs. Each flag is bound to a field of the stage's options
// struct, so `--help` shows the field's default and the same names work in a config file
// (`--config FILE`, lines `name = value`, `#` comments; the command line wins).
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

namespace mgps {

// For an options struct's Check(): prints `message` (which names the stage and the option, e.g.
// "match: window must be >= 1") on its own line to stderr and returns false.
bool OptionError(const std::string& message);

class ArgParser {
 public:
  // usage: "mgps synth [options]"; description: a paragraph printed under it by --help.
  ArgParser(std::string usage, std::string description);

  // Binds --name to a field; the field's current value is the documented default.
  void Add(const std::string& name, bool* value, const std::string& help);
  void Add(const std::string& name, int* value, const std::string& help);
  void Add(const std::string& name, double* value, const std::string& help);
  void Add(const std::string& name, uint64_t* value, const std::string& help);
  void Add(const std::string& name, std::string* value, const std::string& help);
  // A flag that must be given.
  void AddRequired(const std::string& name, std::string* value, const std::string& help);

  // Parses argv[first..argc). Returns false if --help was given (help printed to stdout).
  // Throws UsageError naming the flag for unknown flags, missing values, unparsable values and
  // missing required flags. Integers must be the whole value, decimal, within the field's type
  // (`--dims 4294967312` and `--dims 12abc` are refused, never wrapped or cut); numbers must be the
  // whole value and not overflow. Also handles --quiet (SetQuiet) and --config.
  bool Parse(int argc, const char* const* argv, int first = 1);
  std::string Help() const;
  // True if the flag was given on the command line or in the config file.
  bool WasSet(const std::string& name) const;

 private:
  struct Flag {
    std::string name;
    std::string help;
    std::string default_value;
    bool is_bool = false;
    bool required = false;
    bool seen = false;
    std::function<void(const std::string&)> set;
  };
  Flag& NewFlag(const std::string& name, const std::string& help, std::string default_value);
  Flag* Find(const std::string& name);
  void Apply(Flag* flag, const std::string& value, const std::string& where);
  void ReadConfig(const std::string& path);

  std::string usage_;
  std::string description_;
  std::vector<Flag> flags_;
  bool quiet_ = false;
};

}  // namespace mgps
