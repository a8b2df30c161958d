// Versions of facemvs and the libraries it was built with, for run.json and --version.
#pragma once

#include <nlohmann/json.hpp>

namespace facemvs {

nlohmann::json BuildVersions();

}  // namespace facemvs
