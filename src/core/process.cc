#include "facemvs/core/process.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <sstream>

#include "facemvs/core/error.h"

extern char** environ;

namespace facemvs {

namespace {
std::atomic<pid_t> running_child{0};
}  // namespace

void TerminateRunningChild() {
  const pid_t pid = running_child.load();
  if (pid > 0) ::kill(pid, SIGTERM);
}

std::string FindOnPath(const std::string& program) {
  if (program.find('/') != std::string::npos) {
    return ::access(program.c_str(), X_OK) == 0 ? program : "";
  }
  const char* path = std::getenv("PATH");
  std::stringstream dirs(path ? path : "");
  for (std::string dir; std::getline(dirs, dir, ':');) {
    if (dir.empty()) continue;
    const std::string candidate = dir + "/" + program;
    struct stat st {};
    if (::stat(candidate.c_str(), &st) == 0 && S_ISREG(st.st_mode) &&
        ::access(candidate.c_str(), X_OK) == 0) {
      return candidate;
    }
  }
  return "";
}

int RunProcess(const std::vector<std::string>& argv, const ProcessOptions& options) {
  FACEMVS_CHECK(!argv.empty());
  const std::string exe = FindOnPath(argv[0]);
  if (exe.empty()) ThrowError("'", argv[0], "' is not on PATH; install it (scripts/setup.sh).");
  std::vector<std::string> env_storage;
  for (char** e = environ; *e; ++e) {
    if (std::strncmp(*e, "QT_QPA_PLATFORM=", 16) != 0) env_storage.emplace_back(*e);
  }
  env_storage.emplace_back("QT_QPA_PLATFORM=offscreen");
  for (const auto& e : options.environment) env_storage.push_back(e);
  std::vector<char*> envp, args;
  for (auto& e : env_storage) envp.push_back(e.data());
  envp.push_back(nullptr);
  std::vector<std::string> arg_storage = argv;
  for (auto& a : arg_storage) args.push_back(a.data());
  args.push_back(nullptr);

  int log_fd = -1;
  if (!options.log_path.empty()) {
    log_fd = ::open(options.log_path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
    if (log_fd < 0) ThrowError("Cannot write log file '", options.log_path, "'.");
  }
  int out_fd = -1;
  if (!options.stdout_path.empty()) {
    out_fd = ::open(options.stdout_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (out_fd < 0) {
      if (log_fd >= 0) ::close(log_fd);
      ThrowError("Cannot write '", options.stdout_path, "'.");
    }
  }
  const pid_t pid = ::fork();
  if (pid < 0) {
    if (log_fd >= 0) ::close(log_fd);
    if (out_fd >= 0) ::close(out_fd);
    ThrowError("Cannot start '", argv[0], "': ", std::strerror(errno), ".");
  }
  if (pid == 0) {
    const int null_fd = ::open("/dev/null", O_RDWR);
    ::dup2(null_fd, STDIN_FILENO);
    ::dup2(out_fd >= 0 ? out_fd : log_fd >= 0 ? log_fd : null_fd, STDOUT_FILENO);
    ::dup2(log_fd >= 0 ? log_fd : null_fd, STDERR_FILENO);
    if (!options.working_directory.empty() && ::chdir(options.working_directory.c_str()) != 0) {
      ::_exit(126);
    }
    ::execve(exe.c_str(), args.data(), envp.data());
    ::_exit(127);
  }
  if (log_fd >= 0) ::close(log_fd);
  if (out_fd >= 0) ::close(out_fd);
  running_child.store(pid);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0) {
    if (errno != EINTR) {
      running_child.store(0);
      ThrowError("Lost track of '", argv[0], "'.");
    }
  }
  running_child.store(0);
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  if (WIFSIGNALED(status)) return 128 + WTERMSIG(status);
  return 1;
}

}  // namespace facemvs
