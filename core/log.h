// Stage logging to stderr: a heading, info lines and a one-line summary. --quiet silences info.
#pragma once

#include <string>

namespace mgps {

void SetQuiet(bool quiet);
bool IsQuiet();
// "== text ==" before a stage's work.
void LogHeading(const std::string& text);
// A line of information (silenced by --quiet).
void LogInfo(const std::string& text);
// A warning, always printed.
void LogWarning(const std::string& text);
// The stage's closing line with its key figures, always printed.
void LogSummary(const std::string& text);

// "1m23s", "4.2s".
std::string FormatDuration(double seconds);

// v with `digits` decimals ("%.*f"), for summaries, CSV and reports.
std::string FormatFixed(double v, int digits);
// part / whole as a percentage with `digits` decimals and a % sign ("97.50%"); 0 when whole is 0.
std::string FormatPercent(double part, double whole, int digits);

}  // namespace mgps
