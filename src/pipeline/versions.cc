#include "facemvs/pipeline/versions.h"

#include <CGAL/version.h>
#include <H5public.h>
#include <embree3/rtcore_config.h>

#include <Eigen/Core>
#include <opencv2/core/version.hpp>
#include <string>

#include "facemvs/version.h"

namespace facemvs {

nlohmann::json BuildVersions() {
  return {{"facemvs", FACEMVS_VERSION},
          {"git_commit", FACEMVS_GIT_COMMIT},
          {"opencv", CV_VERSION},
          {"eigen", std::to_string(EIGEN_WORLD_VERSION) + "." + std::to_string(EIGEN_MAJOR_VERSION) +
                        "." + std::to_string(EIGEN_MINOR_VERSION)},
          {"embree", RTC_VERSION_STRING},
          {"cgal", CGAL_VERSION_STR},
          {"hdf5", std::to_string(H5_VERS_MAJOR) + "." + std::to_string(H5_VERS_MINOR) + "." +
                       std::to_string(H5_VERS_RELEASE)},
          {"compiler", __VERSION__}};
}

}  // namespace facemvs
