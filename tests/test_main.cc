// Shared gtest main: seeds every random generator the tests may touch, so runs are repeatable.
#include <cstdlib>
#include <random>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

int main(int argc, char** argv) {
  std::srand(7);
  cv::theRNG().state = 7;
  ::testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
