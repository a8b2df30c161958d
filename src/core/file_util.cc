#include "facemvs/core/file_util.h"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <filesystem>
#include <locale>
#include <sstream>

#include "facemvs/core/error.h"

namespace facemvs {
namespace fs = std::filesystem;

namespace {
std::string TempPathFor(const std::string& path) {
  static std::atomic<int> counter{0};
  return StrCat(path, ".tmp.", ::getpid(), ".", counter++);
}

// Temporary files being written, in fixed storage so that a signal handler can remove them
// (unlink is async-signal-safe; std::string and locks are not).
constexpr int kTempSlots = 256;
constexpr size_t kTempPathMax = 4096;
std::atomic<int> temp_state[kTempSlots];  // 0 free, 1 claimed, 2 holds a path
char temp_path[kTempSlots][kTempPathMax];

int RegisterTemp(const std::string& path) {
  if (path.size() >= kTempPathMax) return -1;
  for (int i = 0; i < kTempSlots; ++i) {
    int expected = 0;
    if (temp_state[i].compare_exchange_strong(expected, 1)) {
      std::copy(path.begin(), path.end(), temp_path[i]);
      temp_path[i][path.size()] = '\0';
      temp_state[i].store(2);
      return i;
    }
  }
  return -1;
}

void UnregisterTemp(int slot) {
  if (slot >= 0) temp_state[slot].store(0);
}
}  // namespace

void RemovePendingTempFiles() {
  for (int i = 0; i < kTempSlots; ++i) {
    if (temp_state[i].load() == 2) ::unlink(temp_path[i]);
  }
}

AtomicOutputFile::AtomicOutputFile(const std::string& path, bool binary)
    : path_(path), temp_path_(TempPathFor(path)) {
  const std::string parent = ParentPath(path);
  if (!parent.empty() && !DirExists(parent)) {
    ThrowError("Cannot write '", path, "': folder '", parent,
               "' does not exist; create it or choose another output path.");
  }
  stream_.open(temp_path_, binary ? std::ios::out | std::ios::binary | std::ios::trunc
                                  : std::ios::out | std::ios::trunc);
  if (!stream_) {
    ThrowError("Cannot write '", path,
               "': permission denied or read-only folder; choose a writable output path.");
  }
  stream_.imbue(std::locale::classic());
  temp_slot_ = RegisterTemp(temp_path_);
}

AtomicOutputFile::~AtomicOutputFile() {
  if (!committed_) {
    stream_.close();
    std::error_code ec;
    fs::remove(temp_path_, ec);
  }
  UnregisterTemp(temp_slot_);
}

void AtomicOutputFile::Commit() {
  stream_.flush();
  const bool ok = static_cast<bool>(stream_);
  stream_.close();
  if (!ok || stream_.fail()) {
    std::error_code ec;
    fs::remove(temp_path_, ec);
    committed_ = true;
    ThrowError("Writing '", path_, "' failed (disk full or I/O error); free space and re-run.");
  }
  std::error_code ec;
  fs::rename(temp_path_, path_, ec);
  committed_ = true;
  if (ec) {
    fs::remove(temp_path_, ec);
    ThrowError("Cannot replace '", path_, "': ", ec.message(), ".");
  }
}

void WriteFileAtomic(const std::string& path, const std::string& bytes) {
  AtomicOutputFile file(path, /*binary=*/true);
  file.stream().write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  file.Commit();
}

void WriteStreamAtomic(const std::string& path, const std::function<void(std::ostream&)>& writer,
                       bool binary) {
  AtomicOutputFile file(path, binary);
  writer(file.stream());
  file.Commit();
}

std::string ReadFileToString(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) ThrowError("Cannot open '", path, "': the file does not exist or is not readable.");
  std::ostringstream buffer;
  buffer << in.rdbuf();
  return buffer.str();
}

bool FileExists(const std::string& path) {
  std::error_code ec;
  return fs::is_regular_file(path, ec);
}

bool DirExists(const std::string& path) {
  std::error_code ec;
  return fs::is_directory(path, ec);
}

void CreateDirs(const std::string& path) {
  std::error_code ec;
  if (fs::is_directory(path, ec)) return;
  fs::create_directories(path, ec);
  if (ec) {
    ThrowError("Cannot create folder '", path, "': ", ec.message(),
               "; choose a writable location.");
  }
}

void EnsureWritableDir(const std::string& dir) {
  CreateDirs(dir);
  if (::access(dir.c_str(), W_OK) != 0) {
    ThrowError("Folder '", dir, "' is not writable; choose another output folder.");
  }
}

std::string JoinPath(const std::string& a, const std::string& b) {
  if (a.empty()) return b;
  return (fs::path(a) / b).string();
}

std::string ParentPath(const std::string& path) { return fs::path(path).parent_path().string(); }

std::string FileStem(const std::string& path) { return fs::path(path).stem().string(); }

std::string FileExtensionLower(const std::string& path) {
  std::string ext = fs::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return ext;
}

std::vector<std::string> ListDirectory(const std::string& dir) {
  std::vector<std::string> names;
  std::error_code ec;
  if (!std::filesystem::is_directory(dir, ec)) return names;
  for (const auto& entry : std::filesystem::directory_iterator(dir, ec)) {
    if (entry.is_regular_file(ec)) names.push_back(entry.path().filename().string());
  }
  std::sort(names.begin(), names.end());
  return names;
}

}  // namespace facemvs
