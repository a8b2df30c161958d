// `facemvs batch`: one pipeline run per capture folder; a failed capture is recorded and
// never stops the others. OUT/summary.csv and OUT/summary.json list them all.
#pragma once

#include <string>
#include <vector>

#include "facemvs/pipeline/run.h"

namespace facemvs {

struct BatchOptions {
  std::string captures_dir;  // each sub-folder is a capture: photos in it or in its images/
  std::string out_dir;       // OUT/NAME is each capture's workspace
  int jobs = 1;              // captures run at the same time
  // Applied to every capture; images_dir, workspace and (when the capture holds a sparse/
  // model) cameras_from / import_path are set per capture.
  RunOptions run;
  void Check() const;
};

struct BatchEntry {
  std::string name;
  std::string status;  // ok | failed
  std::string error;
  double seconds = 0;
  // Held-out figures as eval reports them: over the evaluation masks, misses counted; the
  // masks' covered fraction; PSNR on the covered pixels only.
  double psnr = 0, ssim = 0, coverage = 0, psnr_covered = 0, accuracy_median_mm = 0;
  bool has_images = false, has_geometry = false;
};

std::vector<BatchEntry> RunBatch(const BatchOptions& options);

}  // namespace facemvs
