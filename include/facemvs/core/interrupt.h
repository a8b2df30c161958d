// Ctrl-C and SIGTERM: stop at once, remove half-written files and the running child, say so
// in one sentence. Completed outputs stay (they are renamed into place whole), so running the
// same command again resumes.
#pragma once

namespace facemvs {

void InstallInterruptHandler();

}  // namespace facemvs
