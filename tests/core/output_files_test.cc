// How outputs are written: a device or FIFO in place, a symlink's target beside it, stale
// temporaries of dead writers removed, and an output that is an input refused.
#include <fcntl.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "core/binary_io.h"
#include "core/error.h"
#include "tests/test_util.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

class Outputs : public ::mgps::testing::TempDirTest {
 protected:
  // Names in the folder (no temporaries left behind).
  std::vector<std::string> Names() const {
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(dir_)) names.push_back(e.path().filename().string());
    std::sort(names.begin(), names.end());
    return names;
  }
};

// A PID that is no longer alive: a child that has exited and been reaped.
pid_t DeadPid() {
  const pid_t child = fork();
  if (child == 0) _exit(0);
  int status = 0;
  waitpid(child, &status, 0);
  return child;
}

TEST_F(Outputs, AFifoIsWrittenNotReplaced) {
  const std::string fifo = Path("out.fifo");
  ASSERT_EQ(mkfifo(fifo.c_str(), 0600), 0);
  // The read end first (non-blocking), so the writer's open does not wait.
  const int fd = open(fifo.c_str(), O_RDONLY | O_NONBLOCK);
  ASSERT_GE(fd, 0);
  {
    AtomicFile file(fifo);
    EXPECT_TRUE(file.in_place());
    EXPECT_EQ(file.temp_path(), fifo);
  }
  WriteFileAtomic(fifo, "through the pipe\n");
  std::string got;
  char buf[256];
  ssize_t n;
  while ((n = read(fd, buf, sizeof(buf))) > 0) got.append(buf, n);
  close(fd);
  EXPECT_EQ(got, "through the pipe\n");
  EXPECT_TRUE(fs::is_fifo(fs::symlink_status(fifo)));
  EXPECT_EQ(Names(), std::vector<std::string>{"out.fifo"});
}

TEST_F(Outputs, DevNullStaysACharacterDevice) {
  // Checked before anything is written: a regression must not replace /dev/null (tests may run
  // as root).
  {
    AtomicFile file("/dev/null");
    ASSERT_TRUE(file.in_place());
    ASSERT_EQ(file.temp_path(), "/dev/null");
  }
  WriteFileAtomic("/dev/null", "discarded\n");
  WriteBinaryFile("/dev/null", "MGPSTEST", 1, "payload");
  EXPECT_TRUE(fs::is_character_file(fs::symlink_status("/dev/null")));
  EXPECT_EQ(ReadFileBytes("/dev/null"), "");
  for (const auto& e : fs::directory_iterator("/dev"))
    EXPECT_EQ(e.path().filename().string().rfind("null.tmp.", 0), std::string::npos) << e.path();
}

TEST_F(Outputs, ASymlinkStaysALinkAndItsTargetGetsTheBytes) {
  WriteFileAtomic(Path("real.txt"), "old\n");
  fs::create_symlink("real.txt", Path("link.txt"));   // relative to the link's folder
  fs::create_symlink(Path("link.txt"), Path("chain.txt"));  // a link to the link
  WriteFileAtomic(Path("link.txt"), "new\n");
  EXPECT_TRUE(fs::is_symlink(fs::symlink_status(Path("link.txt"))));
  EXPECT_EQ(fs::read_symlink(Path("link.txt")), fs::path("real.txt"));
  EXPECT_EQ(ReadFileBytes(Path("real.txt")), "new\n");
  WriteFileAtomic(Path("chain.txt"), "newer\n");
  EXPECT_TRUE(fs::is_symlink(fs::symlink_status(Path("chain.txt"))));
  EXPECT_TRUE(fs::is_symlink(fs::symlink_status(Path("link.txt"))));
  EXPECT_EQ(ReadFileBytes(Path("real.txt")), "newer\n");
  // A dangling link: its target is created (with its folder), the link stays.
  fs::create_symlink("sub/later.txt", Path("dangling.txt"));
  WriteFileAtomic(Path("dangling.txt"), "made\n");
  EXPECT_TRUE(fs::is_symlink(fs::symlink_status(Path("dangling.txt"))));
  EXPECT_EQ(ReadFileBytes(Path("sub/later.txt")), "made\n");
  EXPECT_EQ(Names(), (std::vector<std::string>{"chain.txt", "dangling.txt", "link.txt", "real.txt", "sub"}));
}

TEST_F(Outputs, AFolderIsNotAnOutputFile) {
  fs::create_directories(Path("folder"));
  EXPECT_THROW(WriteFileAtomic(Path("folder"), "x"), FileError);
  EXPECT_TRUE(fs::is_directory(Path("folder")));
}

TEST_F(Outputs, StaleTemporariesOfDeadWritersGoOthersStay) {
  const pid_t dead = DeadPid();
  const std::string d = std::to_string(dead), own = std::to_string(::getpid());
  const std::vector<std::string> kept = {
      "out.bin.tmp." + own + ".7",        // this process (another thread may be writing it)
      "out.bin.tmp.1.0",                  // a live process (init)
      "out.bin.tmp." + d + ".0.bak",      // not exactly BASENAME.tmp.PID.N
      "out.bin.tmp." + d + ".x",
      "out.bin.tmp.0.0",                  // PID 0 is no process (kill would signal our group)
      "other.bin.tmp." + d + ".0",        // another output's
      "out.bin.tmp." + d,
  };
  const std::vector<std::string> stale = {"out.bin.tmp." + d + ".0", "out.bin.tmp." + d + ".12"};
  for (const std::string& name : kept) std::ofstream(Path(name)) << "kept";
  for (const std::string& name : stale) std::ofstream(Path(name)) << std::string(1000, 'x');
  WriteFileAtomic(Path("out.bin"), "fresh");
  EXPECT_EQ(ReadFileBytes(Path("out.bin")), "fresh");
  for (const std::string& name : stale) EXPECT_FALSE(fs::exists(Path(name))) << name;
  for (const std::string& name : kept) EXPECT_TRUE(fs::exists(Path(name))) << name;
  EXPECT_EQ(RemoveStaleTemporaries(Path("out.bin")), 0u);
  // The folder is listed once per process: a temporary left after that stays until another
  // process writes there (or RemoveStaleTemporaries is asked), and the other output's goes when
  // that output is written.
  std::ofstream(Path("out.bin.tmp." + d + ".3")) << "stale";
  WriteFileAtomic(Path("out.bin"), "fresh again");
  EXPECT_TRUE(fs::exists(Path("out.bin.tmp." + d + ".3")));
  EXPECT_EQ(RemoveStaleTemporaries(Path("out.bin")), 1u);
  WriteFileAtomic(Path("other.bin"), "other");
  EXPECT_FALSE(fs::exists(Path("other.bin.tmp." + d + ".0")));
  // Through a symlink, the target's temporaries are the ones cleaned (a folder new to this
  // process, so that it is listed).
  fs::create_directories(Path("sub"));
  std::ofstream(Path("sub/out.bin.tmp." + d + ".3")) << "stale";
  fs::create_symlink("sub/out.bin", Path("alias.bin"));
  WriteFileAtomic(Path("alias.bin"), "again");
  EXPECT_FALSE(fs::exists(Path("sub/out.bin.tmp." + d + ".3")));
  EXPECT_EQ(ReadFileBytes(Path("sub/out.bin")), "again");
}

TEST_F(Outputs, ManyFilesIntoOneFolderListItOnce) {
  // The features stage writes one .feat per frame into one folder: the clean-up before each
  // write must not list the folder again (it did, O(N^2) over a stage). A stale temporary made
  // after the first write stays: proof that the later writes did not list the folder.
  const std::string d = std::to_string(DeadPid());
  WriteFileAtomic(Path("f0.feat"), "0");
  for (int i = 1; i < 200; ++i) {
    std::ofstream(Path("f" + std::to_string(i) + ".feat.tmp." + d + ".0")) << "stale";
    WriteFileAtomic(Path("f" + std::to_string(i) + ".feat"), std::to_string(i));
  }
  size_t stale = 0;
  for (const auto& e : fs::directory_iterator(dir_)) stale += e.path().string().find(".tmp.") != std::string::npos;
  EXPECT_EQ(stale, 199u);
  EXPECT_EQ(ReadFileBytes(Path("f199.feat")), "199");
}

TEST_F(Outputs, AnOutputThatIsAnInputIsRefused) {
  WriteFileAtomic(Path("a.csv"), "a\n");
  WriteFileAtomic(Path("b.csv"), "b\n");
  fs::create_symlink("a.csv", Path("link.csv"));
  fs::create_hard_link(Path("a.csv"), Path("hard.csv"));
  EXPECT_THROW(RefuseOutputIsInput(Path("a.csv"), {Path("b.csv"), Path("a.csv")}, "test"), UsageError);
  EXPECT_THROW(RefuseOutputIsInput(Path("link.csv"), {Path("a.csv")}, "test"), UsageError);
  EXPECT_THROW(RefuseOutputIsInput(Path("a.csv"), {Path("hard.csv")}, "test"), UsageError);
  EXPECT_THROW(RefuseOutputIsInput((dir_ / "." / "sub" / ".." / "a.csv").string(), {Path("a.csv")}, "test"),
               UsageError);
  // Relative spellings: `./a` vs `a`, from inside the folder.
  const fs::path cwd = fs::current_path();
  fs::current_path(dir_);
  EXPECT_THROW(RefuseOutputIsInput("./a.csv", {"a.csv"}, "test"), UsageError);
  EXPECT_THROW(RefuseOutputIsInput("new.csv", {Path("new.csv")}, "test"), UsageError);  // neither exists yet
  EXPECT_NO_THROW(RefuseOutputIsInput("./c.csv", {"a.csv", "b.csv"}, "test"));
  fs::current_path(cwd);
  EXPECT_NO_THROW(RefuseOutputIsInput(Path("b.csv"), {Path("a.csv"), "", Path("none.csv")}, "test"));
  EXPECT_NO_THROW(RefuseOutputIsInput("", {Path("a.csv")}, "test"));
  // Writing to a device destroys nothing.
  EXPECT_NO_THROW(RefuseOutputIsInput("/dev/null", {"/dev/null"}, "test"));
  try {
    RefuseOutputIsInput(Path("link.csv"), {Path("b.csv"), Path("a.csv")}, "stage");
    FAIL() << "not refused";
  } catch (const UsageError& e) {
    const std::string what = e.what();
    EXPECT_EQ(what.rfind("stage: ", 0), 0u) << what;
    EXPECT_NE(what.find(Path("link.csv")), std::string::npos) << what;
    EXPECT_NE(what.find(Path("a.csv")), std::string::npos) << what;
  }
}

}  // namespace
}  // namespace mgps
