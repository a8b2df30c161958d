// Running external programs (COLMAP) without a shell: arguments passed as they are, output
// appended to a log file, no display needed.
#pragma once

#include <string>
#include <vector>

namespace facemvs {

// Full path of `program` found on PATH, or "" when absent.
std::string FindOnPath(const std::string& program);

struct ProcessOptions {
  std::string log_path;  // stdout and stderr are appended here
  // Extra environment entries, NAME=VALUE (QT_QPA_PLATFORM=offscreen is always set).
  std::vector<std::string> environment;
  // The child's working directory; empty keeps the parent's.
  std::string working_directory;
  // When set, stdout alone is written here (replaced) and stderr goes to log_path.
  std::string stdout_path;
};

// Runs argv[0] (searched on PATH) and waits; returns its exit status (128 + signal when it was
// killed). Throws when it cannot be started.
int RunProcess(const std::vector<std::string>& argv, const ProcessOptions& options);

// Sends SIGTERM to the child RunProcess is waiting for, if any. Async-signal-safe.
void TerminateRunningChild();

}  // namespace facemvs
