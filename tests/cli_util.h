// Running the facemvs binary from tests: its exit status, stdout and stderr.
#pragma once

#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "facemvs/core/file_util.h"

namespace facemvs {

struct Result {
  int exit_code = -1;
  std::string out, err;
};

inline std::string Quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

inline Result RunCommand(const std::string& command) {
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / "facemvs_cli_io";
  std::filesystem::create_directories(dir);
  const std::string tag = std::to_string(::getpid());
  const std::string out = (dir / ("out." + tag)).string(), err = (dir / ("err." + tag)).string();
  const int status = std::system((command + " >" + out + " 2>" + err + " </dev/null").c_str());
  Result r;
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = ReadFileToString(out);
  r.err = ReadFileToString(err);
  return r;
}

inline Result Facemvs(const std::string& args) { return RunCommand(Quote(FACEMVS_BINARY) + " " + args); }

inline std::filesystem::path Scratch(const std::string& name) {
  const std::filesystem::path p = std::filesystem::temp_directory_path() / "facemvs_cli_test" / name;
  std::filesystem::remove_all(p);
  std::filesystem::create_directories(p.parent_path());
  return p;
}

// One clear sentence: one line on stderr, naming the command, ending with a full stop.
// Warnings printed on the way (a view without a face, say) are not part of it.
inline void ExpectOneSentence(const Result& r, const std::string& needle) {
  EXPECT_NE(r.exit_code, 0);
  std::istringstream lines(r.err);
  std::vector<std::string> non_empty;
  for (std::string line; std::getline(lines, line);) {
    if (!line.empty() && line.rfind("[facemvs warning]", 0) != 0) non_empty.push_back(line);
  }
  ASSERT_EQ(non_empty.size(), 1u) << r.err;
  EXPECT_EQ(non_empty[0].rfind("facemvs", 0), 0u) << non_empty[0];
  EXPECT_EQ(non_empty[0].back(), '.') << non_empty[0];
  EXPECT_NE(non_empty[0].find(needle), std::string::npos) << non_empty[0];
}

}  // namespace facemvs
