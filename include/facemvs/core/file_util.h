// Atomic file output: write to a temporary file beside the target, then rename, so a killed
// run never leaves a half-written file that a later stage would trust.
#pragma once

#include <fstream>
#include <functional>
#include <string>
#include <vector>

namespace facemvs {

// Writes through a temporary file; Commit() renames it onto the target. Destroyed without
// Commit(), it removes the temporary file and the target stays as it was.
class AtomicOutputFile {
 public:
  explicit AtomicOutputFile(const std::string& path, bool binary = false);
  ~AtomicOutputFile();
  AtomicOutputFile(const AtomicOutputFile&) = delete;
  AtomicOutputFile& operator=(const AtomicOutputFile&) = delete;

  // The stream to write to; imbued with the classic locale.
  std::ofstream& stream() { return stream_; }
  // Flushes, checks for write errors (a full disk, for example) and renames.
  void Commit();

 private:
  std::string path_;
  std::string temp_path_;
  std::ofstream stream_;
  bool committed_ = false;
  int temp_slot_ = -1;  // for RemovePendingTempFiles
};

// Removes the temporary files of atomic writes still in progress. Async-signal-safe: for an
// interrupt handler, so that Ctrl-C leaves nothing half-written behind.
void RemovePendingTempFiles();

// Writes `bytes` to `path` atomically.
void WriteFileAtomic(const std::string& path, const std::string& bytes);
// Calls `writer` on an atomic stream and commits it.
void WriteStreamAtomic(const std::string& path, const std::function<void(std::ostream&)>& writer,
                       bool binary = false);

std::string ReadFileToString(const std::string& path);
bool FileExists(const std::string& path);
bool DirExists(const std::string& path);
// Creates the folder and its parents; throws with a clear message when it cannot.
void CreateDirs(const std::string& path);
// Throws unless `dir` exists (or can be created) and a file can be written in it.
void EnsureWritableDir(const std::string& dir);
std::string JoinPath(const std::string& a, const std::string& b);
std::string ParentPath(const std::string& path);
std::string FileStem(const std::string& path);
std::string FileExtensionLower(const std::string& path);
// Names of the regular files in `dir`, sorted; empty when `dir` does not exist.
std::vector<std::string> ListDirectory(const std::string& dir);

}  // namespace facemvs
