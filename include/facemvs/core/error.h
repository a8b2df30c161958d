// One error policy for the whole project: bad input throws facemvs::Error with one clear
// sentence (what failed, which file, what to do); broken internal invariants abort through
// FACEMVS_CHECK.
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>

namespace facemvs {

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message) : std::runtime_error(message) {}
};

// Concatenates its arguments with operator<< into one message.
template <typename... Args>
std::string StrCat(const Args&... args) {
  std::ostringstream out;
  (out << ... << args);
  return out.str();
}

template <typename... Args>
[[noreturn]] void ThrowError(const Args&... args) {
  throw Error(StrCat(args...));
}

namespace internal {
[[noreturn]] void CheckFailed(const char* expr, const char* file, int line);
}  // namespace internal

}  // namespace facemvs

// Internal invariant (a programming error if it fails, never a user error).
#define FACEMVS_CHECK(expr) \
  ((expr) ? (void)0 : ::facemvs::internal::CheckFailed(#expr, __FILE__, __LINE__))
