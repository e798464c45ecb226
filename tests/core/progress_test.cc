#include <chrono>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "core/log.h"
#include "core/progress.h"
#include "tests/test_util.h"

namespace mgps {
namespace {

TEST(StageProgress, TheDefaultReportsNothing) {
  const StageProgress none;
  EXPECT_FALSE(static_cast<bool>(none.Loop("frames")));
}

TEST(StageProgress, ANestedStageReportsThroughTheOuterOneWithItsLabelsPrefixed) {
  const ::mgps::testing::RecordingProgress outer;
  const NestedProgress inner(outer, "map features: ");
  inner.Loop("frames")(3, 10);
  outer.Loop("control steps")(1, 2);
  inner.Loop("frames")(10, 10);
  EXPECT_EQ(outer.labels(), (std::vector<std::string>{"map features: frames", "control steps"}));
  const auto* frames = outer.Find("map features: frames");
  ASSERT_NE(frames, nullptr);
  EXPECT_EQ(frames->calls, 2u);
  EXPECT_EQ(frames->done, 10u);
  EXPECT_EQ(frames->total, 10u);
}

TEST(StageProgress, TheConsoleTakesReportsOfSeveralLoopsFromSeveralThreads) {
  SetQuiet(true);
  {
    ConsoleProgress console;
    const ProgressCallback images = console.Loop("images"), repeats = console.Loop("repeat check");
    std::vector<std::thread> threads;
    for (int t = 0; t < 4; ++t)
      threads.emplace_back([&, t] {
        for (size_t k = 1; k <= 200; ++k) (t % 2 ? images : repeats)(k, 200);
      });
    for (std::thread& t : threads) t.join();
    console.Finish();
    console.Finish();  // once is enough; again does nothing
  }
  SetQuiet(false);
}

TEST(StageProgress, ALineStartedAtTheLoopsFirstReportCountsItsRateFromThere) {
  // The console starts a loop's line when the first item is done: that item took no time on
  // the line's clock, so its first line gives no rate (once it gave 1039501.04/s).
  ::testing::internal::CaptureStderr();
  {
    ConsoleProgress console;
    console.Loop("queries")(1, 200);
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    console.Loop("queries")(200, 200);
  }
  const std::string text = ::testing::internal::GetCapturedStderr();
  const size_t first_end = text.find('\n');
  ASSERT_NE(first_end, std::string::npos) << text;
  const std::string first = text.substr(0, first_end);
  EXPECT_NE(first.find("1/200 queries"), std::string::npos) << first;
  EXPECT_EQ(first.find("/s"), std::string::npos) << first;
  // The final line: 199 items in about 20 ms, well under 1e5/s.
  const size_t rate_at = text.find(" (", text.find("200/200 queries in"));
  ASSERT_NE(rate_at, std::string::npos) << text;
  const double rate = std::stod(text.substr(rate_at + 2));
  EXPECT_GT(rate, 0.0);
  EXPECT_LT(rate, 1e5) << text;
}

}  // namespace
}  // namespace mgps
