#include "core/log.h"

#include <atomic>
#include <cstdio>
#include <iostream>
#include <iomanip>
#include <mutex>
#include <sstream>

namespace mgps {
namespace {
std::atomic<bool> g_quiet{false};
std::mutex g_log_mutex;
}  // namespace

void SetQuiet(bool quiet) { g_quiet = quiet; }
bool IsQuiet() { return g_quiet; }

void LogHeading(const std::string& text) {
  if (g_quiet) return;
  std::lock_guard<std::mutex> lock(g_log_mutex);
  std::cerr << "== " << text << " ==\n";
}

void LogInfo(const std::string& text) {
  if (g_quiet) return;
  std::lock_guard<std::mutex> lock(g_log_mutex);
  std::cerr << text << "\n";
}

void LogWarning(const std::string& text) {
  std::lock_guard<std::mutex> lock(g_log_mutex);
  std::cerr << "warning: " << text << "\n";
}

void LogSummary(const std::string& text) {
  std::lock_guard<std::mutex> lock(g_log_mutex);
  std::cerr << text << "\n";
}

std::string FormatDuration(double seconds) {
  char buf[64];
  if (seconds < 60) {
    std::snprintf(buf, sizeof(buf), "%.1fs", seconds);
  } else if (seconds < 3600) {
    std::snprintf(buf, sizeof(buf), "%dm%02ds", int(seconds) / 60, int(seconds) % 60);
  } else {
    std::snprintf(buf, sizeof(buf), "%dh%02dm", int(seconds) / 3600, (int(seconds) / 60) % 60);
  }
  return buf;
}

std::string FormatPercent(double part, double whole, int digits) {
  return FormatFixed(whole != 0 ? 100.0 * part / whole : 0.0, digits) + "%";
}

std::string FormatFixed(double v, int digits) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(digits) << v;
  return s.str();
}

}  // namespace mgps
