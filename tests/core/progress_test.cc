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

}  // namespace
}  // namespace mgps
