// The report of one `run`: figures, plots' data and the 3D viewer's files written into
// WS/eval (one folder that opens from disk), then eval/report.{json,html}.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "facemvs/pipeline/run.h"

namespace facemvs {

struct RunReportInputs {
  std::string workspace;
  const RunOptions* options = nullptr;
  std::vector<StageStatus> stages;
  nlohmann::json report;  // what the eval stage measured ("images", "geometry")
};

// Returns the whole report (also written to WS/eval/report.json and report.html).
nlohmann::json WriteRunReport(const RunReportInputs& in);

}  // namespace facemvs
