#include "core/options.h"

#include <cctype>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <limits>
#include <sstream>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/log.h"

namespace mgps {

bool OptionError(const std::string& message) {
  std::cerr << message << "\n";
  return false;
}

namespace {

std::string Trim(const std::string& s) {
  const size_t a = s.find_first_not_of(" \t\r\n");
  if (a == std::string::npos) return "";
  const size_t b = s.find_last_not_of(" \t\r\n");
  return s.substr(a, b - a + 1);
}

template <typename T>
std::string ToText(const T& v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

// The whole of v as a decimal T (an optional sign, digits, nothing else), or UsageError naming
// the flag: no wrapping into range (4294967312 is not 16), no trailing garbage ("12abc").
template <typename T>
T ParseInteger(const std::string& name, const std::string& v) {
  const bool is_signed = std::numeric_limits<T>::is_signed;
  const char* kind = is_signed ? "an integer" : "a non-negative integer";
  const char* first = v.data();
  const char* last = v.data() + v.size();
  if (first != last && *first == '+') ++first;  // from_chars takes '-' only
  T x{};
  const auto [end, ec] = std::from_chars(first, last, x);
  if (ec == std::errc::result_out_of_range && end == last)
    throw UsageError("--" + name + ": " + v + " is out of range (" + ToText(+std::numeric_limits<T>::min()) +
                     " to " + ToText(+std::numeric_limits<T>::max()) + ")");
  if (first == last || ec != std::errc() || end != last || (first != v.data() && *first == '-'))
    throw UsageError("--" + name + ": expected " + std::string(kind) + ", got '" + v + "'");
  return x;
}

}  // namespace

ArgParser::ArgParser(std::string usage, std::string description)
    : usage_(std::move(usage)), description_(std::move(description)) {
  Add("quiet", &quiet_, "silence progress and info lines");
}

ArgParser::Flag& ArgParser::NewFlag(const std::string& name, const std::string& help,
                                    std::string default_value) {
  Flag f;
  f.name = name;
  f.help = help;
  f.default_value = std::move(default_value);
  flags_.push_back(std::move(f));
  return flags_.back();
}

void ArgParser::Add(const std::string& name, bool* value, const std::string& help) {
  Flag& f = NewFlag(name, help, *value ? "true" : "false");
  f.is_bool = true;
  f.set = [value, name](const std::string& v) {
    if (v == "" || v == "1" || v == "true" || v == "yes" || v == "on") {
      *value = true;
    } else if (v == "0" || v == "false" || v == "no" || v == "off") {
      *value = false;
    } else {
      throw UsageError("--" + name + ": expected true or false, got '" + v + "'");
    }
  };
}

void ArgParser::Add(const std::string& name, int* value, const std::string& help) {
  NewFlag(name, help, ToText(*value)).set = [value, name](const std::string& v) {
    *value = ParseInteger<int>(name, v);
  };
}

void ArgParser::Add(const std::string& name, double* value, const std::string& help) {
  NewFlag(name, help, ToText(*value)).set = [value, name](const std::string& v) {
    char* end = nullptr;
    errno = 0;
    const double x = std::strtod(v.c_str(), &end);
    if (v.empty() || std::isspace(static_cast<unsigned char>(v[0])) || *end != '\0')
      throw UsageError("--" + name + ": expected a number, got '" + v + "'");
    if (errno == ERANGE && std::isinf(x)) throw UsageError("--" + name + ": " + v + " is out of range");
    *value = x;
  };
}

void ArgParser::Add(const std::string& name, uint64_t* value, const std::string& help) {
  NewFlag(name, help, ToText(*value)).set = [value, name](const std::string& v) {
    *value = ParseInteger<uint64_t>(name, v);
  };
}

void ArgParser::Add(const std::string& name, std::string* value, const std::string& help) {
  NewFlag(name, help, *value).set = [value](const std::string& v) { *value = v; };
}

void ArgParser::AddRequired(const std::string& name, std::string* value, const std::string& help) {
  Add(name, value, help);
  flags_.back().required = true;
}

ArgParser::Flag* ArgParser::Find(const std::string& name) {
  for (Flag& f : flags_)
    if (f.name == name) return &f;
  return nullptr;
}

bool ArgParser::WasSet(const std::string& name) const {
  for (const Flag& f : flags_)
    if (f.name == name) return f.seen;
  return false;
}

void ArgParser::Apply(Flag* flag, const std::string& value, const std::string& where) {
  try {
    flag->set(value);
  } catch (const UsageError& e) {
    throw UsageError(where.empty() ? e.what() : where + ": " + e.what());
  }
  flag->seen = true;
}

void ArgParser::ReadConfig(const std::string& path) {
  if (!std::filesystem::exists(path)) throw FileError(path, "cannot open config file");
  std::istringstream in(ReadFileBytes(path));
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    const size_t hash = line.find('#');
    if (hash != std::string::npos) line = line.substr(0, hash);
    line = Trim(line);
    if (line.empty()) continue;
    size_t sep = line.find('=');
    if (sep == std::string::npos) sep = line.find_first_of(" \t");
    const std::string key = Trim(line.substr(0, sep));
    const std::string value = sep == std::string::npos ? "" : Trim(line.substr(sep + 1));
    Flag* f = Find(key);
    const std::string where = path + ":" + std::to_string(line_no);
    if (!f || key == "config") throw UsageError(where + ": unknown option '" + key + "'");
    Apply(f, value, where);
  }
}

bool ArgParser::Parse(int argc, const char* const* argv, int first) {
  // The config file first, so that the command line overrides it.
  for (int i = first; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--config" && i + 1 < argc) ReadConfig(argv[i + 1]);
    if (a.rfind("--config=", 0) == 0) ReadConfig(a.substr(9));
  }
  for (int i = first; i < argc; ++i) {
    std::string a = argv[i];
    if (a == "--help" || a == "-h") {
      std::cout << Help();
      return false;
    }
    if (a.rfind("--", 0) != 0) throw UsageError("unexpected argument '" + a + "' (flags start with --)");
    a = a.substr(2);
    std::string value;
    bool has_value = false;
    const size_t eq = a.find('=');
    if (eq != std::string::npos) {
      value = a.substr(eq + 1);
      a = a.substr(0, eq);
      has_value = true;
    }
    if (a == "config") {
      if (!has_value) ++i;
      continue;
    }
    Flag* f = Find(a);
    if (!f && a.rfind("no-", 0) == 0 && !has_value) {
      Flag* b = Find(a.substr(3));
      if (b && b->is_bool) {
        Apply(b, "false", "");
        continue;
      }
    }
    if (!f) throw UsageError("unknown flag --" + a + " (see --help)");
    if (!has_value && !f->is_bool) {
      if (i + 1 >= argc) throw UsageError("--" + a + " needs a value");
      value = argv[++i];
    }
    Apply(f, value, "");
  }
  for (const Flag& f : flags_)
    if (f.required && !f.seen) throw UsageError("missing required flag --" + f.name + " (see --help)");
  if (quiet_) SetQuiet(true);
  return true;
}

std::string ArgParser::Help() const {
  std::ostringstream s;
  s << "usage: " << usage_ << "\n\n" << description_ << "\n\noptions:\n";
  for (const Flag& f : flags_) {
    std::string left = "  --" + f.name + (f.is_bool ? "" : " VALUE");
    if (left.size() < 28) left.resize(28, ' ');
    else left += "\n" + std::string(28, ' ');
    s << left << f.help;
    if (f.required) {
      s << " (required)";
    } else if (!f.default_value.empty()) {
      s << " [default: " << f.default_value << "]";
    }
    s << "\n";
  }
  s << "  --config FILE             read options from FILE (lines 'name = value')\n";
  s << "  --help                    show this help\n";
  return s.str();
}

}  // namespace mgps
