// An advisory lock on a folder that a stage writes into (flock(2) on FOLDER/.mgps.lock), so two
// stages cannot interleave their files there: two `mgps features` runs with different settings
// into one work folder would otherwise leave a mixed set of .feat files.
//
// Writers take the lock exclusively, readers shared; neither waits: a second writer (or a
// reader while a writer holds it, or a writer while readers hold it) gets a FileError at once
// naming the folder and, where the writer recorded it, its stage and PID. The lock goes with
// the process (a killed stage leaves no stale lock; the .mgps.lock file itself stays). flock
// locks are per open file description: two FolderLocks in one process conflict like two
// processes. On a network file system flock may be local to each machine.
//
// A folder can carry more locks than its own, under other names (`name`): the chunk tasks of a
// stage hold the folder shared, so that they run side by side but never beside a whole-folder
// writer, and their own chunk's lock exclusive (FOLDER/.mgps.lock.<chunk>).
#pragma once

#include <string>

namespace mgps {

class FolderLock {
 public:
  enum class Mode { kShared, kExclusive };
  // Creates the folder if needed. `stage` names the holder in the messages ("features"); `name`
  // is the lock file's name in the folder.
  FolderLock(const std::string& folder, Mode mode, const std::string& stage,
             const std::string& name = kDefaultName);
  ~FolderLock();
  FolderLock(const FolderLock&) = delete;
  FolderLock& operator=(const FolderLock&) = delete;

  static constexpr const char* kDefaultName = ".mgps.lock";
  // FOLDER/NAME
  static std::string LockPath(const std::string& folder, const std::string& name = kDefaultName);

 private:
  int fd_ = -1;
};

}  // namespace mgps
