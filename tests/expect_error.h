// Test helper: a call must throw facemvs::Error whose message mentions `needle`.
#pragma once

#include <gtest/gtest.h>

#include <string>

#include "facemvs/core/error.h"

namespace facemvs {

template <typename F>
void ExpectErrorContaining(F&& call, const std::string& needle) {
  try {
    call();
    ADD_FAILURE() << "no facemvs::Error thrown; expected one mentioning '" << needle << "'";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
  }
}

}  // namespace facemvs
