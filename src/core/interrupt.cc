#include "facemvs/core/interrupt.h"

#include <unistd.h>

#include <csignal>
#include <cstring>

#include "facemvs/core/file_util.h"
#include "facemvs/core/process.h"

namespace facemvs {
namespace {

extern "C" void OnInterrupt(int signal) {
  TerminateRunningChild();
  RemovePendingTempFiles();
  static const char kMessage[] =
      "facemvs: interrupted; half-written files were removed, so running the same command again "
      "resumes.\n";
  const ssize_t ignored = ::write(STDERR_FILENO, kMessage, sizeof(kMessage) - 1);
  (void)ignored;
  ::_exit(128 + signal);
}

}  // namespace

void InstallInterruptHandler() {
  struct sigaction action;
  std::memset(&action, 0, sizeof(action));
  action.sa_handler = OnInterrupt;
  sigemptyset(&action.sa_mask);
  ::sigaction(SIGINT, &action, nullptr);
  ::sigaction(SIGTERM, &action, nullptr);
}

}  // namespace facemvs
