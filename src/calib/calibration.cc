#include "facemvs/calib/calibration.h"

#include <algorithm>
#include <filesystem>
#include <mutex>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "facemvs/core/camera_json.h"
#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/logging.h"
#include "facemvs/core/progress.h"

namespace facemvs {
namespace fs = std::filesystem;
namespace {

struct View {
  std::string name;
  std::vector<cv::Point2f> corners;
};

bool IsImageFile(const fs::path& p) {
  const std::string ext = FileExtensionLower(p.string());
  return ext == ".png" || ext == ".jpg" || ext == ".jpeg" || ext == ".tif" || ext == ".tiff" ||
         ext == ".bmp";
}

// The classic detector with sub-pixel refinement first (OpenCV's reference calibrations use
// it); the sector-based detector for boards the classic one misses.
bool FindCorners(const cv::Mat& gray, const cv::Size& size, std::vector<cv::Point2f>* corners) {
  if (cv::findChessboardCorners(gray, size, *corners,
                                cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE)) {
    cv::cornerSubPix(gray, *corners, cv::Size(11, 11), cv::Size(-1, -1),
                     cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 50, 1e-4));
    return true;
  }
  return cv::findChessboardCornersSB(gray, size, *corners,
                                     cv::CALIB_CB_EXHAUSTIVE | cv::CALIB_CB_ACCURACY);
}

int CalibrationFlags(const CalibrationOptions& o) {
  int flags = 0;
  if (o.fix_aspect) flags |= cv::CALIB_FIX_ASPECT_RATIO;
  switch (o.model) {
    case CalibrationModel::kPinhole:
      flags |= cv::CALIB_FIX_K1 | cv::CALIB_FIX_K2 | cv::CALIB_FIX_K3 | cv::CALIB_ZERO_TANGENT_DIST;
      break;
    case CalibrationModel::kRadial:
      flags |= cv::CALIB_FIX_K3 | cv::CALIB_ZERO_TANGENT_DIST;
      break;
    case CalibrationModel::kOpenCV:
      break;
  }
  return flags;
}

struct Solution {
  cv::Mat k, dist;
  double rms = 0;
  std::vector<double> per_view;
};

Solution Solve(const std::vector<View>& views, const std::vector<cv::Point3f>& board,
               const cv::Size& image_size, int flags) {
  std::vector<std::vector<cv::Point3f>> object(views.size(), board);
  std::vector<std::vector<cv::Point2f>> image;
  for (const View& v : views) image.push_back(v.corners);
  Solution s;
  s.k = cv::Mat::eye(3, 3, CV_64F);
  s.dist = cv::Mat::zeros(5, 1, CV_64F);
  std::vector<cv::Mat> rvecs, tvecs;
  s.rms = cv::calibrateCamera(object, image, image_size, s.k, s.dist, rvecs, tvecs, flags,
                              cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS,
                                               100, 1e-12));
  for (size_t i = 0; i < views.size(); ++i) {
    std::vector<cv::Point2f> projected;
    cv::projectPoints(board, rvecs[i], tvecs[i], s.k, s.dist, projected);
    double sum = 0;
    for (size_t j = 0; j < projected.size(); ++j) {
      const cv::Point2f d = projected[j] - views[i].corners[j];
      sum += d.dot(d);
    }
    s.per_view.push_back(std::sqrt(sum / projected.size()));
  }
  return s;
}

}  // namespace

CalibrationModel CalibrationModelFromName(const std::string& name) {
  if (name == "pinhole") return CalibrationModel::kPinhole;
  if (name == "radial") return CalibrationModel::kRadial;
  if (name == "opencv") return CalibrationModel::kOpenCV;
  ThrowError("--model must be pinhole, radial or opencv (got '", name, "').");
}

void ParseBoardSize(const std::string& text, int* columns, int* rows) {
  const auto x = text.find('x');
  try {
    size_t a = 0, b = 0;
    if (x == std::string::npos) throw std::invalid_argument("no x");
    *columns = std::stoi(text.substr(0, x), &a);
    *rows = std::stoi(text.substr(x + 1), &b);
    if (a != x || b != text.size() - x - 1) throw std::invalid_argument("extra");
  } catch (const std::exception&) {
    ThrowError("--board '", text, "' is not of the form COLUMNSxROWS of inner corners (e.g. 9x6).");
  }
}

void CalibrationOptions::Check() const {
  if (images_dir.empty()) ThrowError("calibrate needs --images.");
  if (!DirExists(images_dir)) ThrowError("Calibration folder '", images_dir, "' does not exist.");
  if (board_columns < 2 || board_rows < 2) {
    ThrowError("The board needs at least 2x2 inner corners (got ", board_columns, "x", board_rows,
               ").");
  }
  if (board_columns == board_rows) {
    ThrowError("A square board (", board_columns, "x", board_rows,
               " inner corners) is ambiguous in orientation; use a board with unequal sides.");
  }
  if (!(square_m > 0 && square_m < 1)) ThrowError("--square must be in metres, between 0 and 1.");
  if (!(outlier_factor > 1)) ThrowError("The outlier factor must be above 1.");
}

nlohmann::json CalibrationResult::ToJson(const CalibrationOptions& o) const {
  nlohmann::json j = CameraToJson(camera);
  j["rms_px"] = rms_px;
  j["images_used"] = used;
  j["images_without_board"] = not_found;
  j["images_rejected"] = rejected;
  j["image_rms_px"] = image_rms_px;
  j["board"] = {{"inner_corners", {o.board_columns, o.board_rows}}, {"square_m", o.square_m}};
  const Intrinsics k = camera.GetIntrinsics();
  j["intrinsics"] = {{"fx", k.fx}, {"fy", k.fy}, {"cx", k.cx}, {"cy", k.cy}, {"k1", k.k1},
                     {"k2", k.k2}, {"p1", k.p1}, {"p2", k.p2}, {"k3", k.k3}};
  return j;
}

CalibrationResult RunCalibration(const CalibrationOptions& o) {
  o.Check();
  std::vector<std::string> paths;
  for (const auto& entry : fs::directory_iterator(o.images_dir)) {
    if (entry.is_regular_file() && IsImageFile(entry.path())) paths.push_back(entry.path().string());
  }
  std::sort(paths.begin(), paths.end());
  if (paths.size() < 3) {
    ThrowError("Calibration folder '", o.images_dir, "' holds ", paths.size(),
               " images; take 10-20 photos of the chessboard from different angles.");
  }
  const cv::Size board_size(o.board_columns, o.board_rows);
  std::vector<View> views(paths.size());
  std::vector<uint8_t> found(paths.size(), 0);
  cv::Size image_size;
  std::string first_sized;
  std::mutex mutex;
  Progress progress("corners", paths.size());
  cv::parallel_for_(cv::Range(0, static_cast<int>(paths.size())), [&](const cv::Range& range) {
    for (int i = range.start; i < range.end; ++i) {
      const cv::Mat gray = ReadGrayImage(paths[i]);
      {
        std::lock_guard<std::mutex> lock(mutex);
        if (image_size.area() == 0) image_size = gray.size(), first_sized = paths[i];
        if (gray.size() != image_size) {
          ThrowError("Calibration image '", paths[i], "' is ", gray.cols, "x", gray.rows,
                     " but '", first_sized, "' is ", image_size.width, "x", image_size.height,
                     "; use photos from one camera at one resolution.");
        }
      }
      views[i].name = fs::path(paths[i]).filename().string();
      found[i] = FindCorners(gray, board_size, &views[i].corners);
      progress.Tick();
    }
  });
  progress.Finish();

  CalibrationResult result;
  std::vector<View> with_board;
  for (size_t i = 0; i < views.size(); ++i) {
    if (found[i]) {
      with_board.push_back(views[i]);
    } else {
      result.not_found.push_back(views[i].name);
      LogWarning("calibrate: no ", o.board_columns, "x", o.board_rows, " board found in ",
                 views[i].name, "; skipped");
    }
  }
  if (with_board.size() < 3) {
    ThrowError("A ", o.board_columns, "x", o.board_rows, " chessboard was found in only ",
               with_board.size(), " of ", paths.size(), " images in '", o.images_dir,
               "'; check --board (inner corners) and that the whole board is in view.");
  }
  std::vector<cv::Point3f> board;
  for (int r = 0; r < o.board_rows; ++r) {
    for (int c = 0; c < o.board_columns; ++c) {
      board.emplace_back(static_cast<float>(c * o.square_m), static_cast<float>(r * o.square_m), 0);
    }
  }
  const int flags = CalibrationFlags(o);
  Solution s = Solve(with_board, board, image_size, flags);
  for (size_t i = 0; i < with_board.size(); ++i) {
    result.image_rms_px[with_board[i].name] = s.per_view[i];
  }
  std::vector<double> sorted = s.per_view;
  std::sort(sorted.begin(), sorted.end());
  const double median = sorted[sorted.size() / 2];
  const double limit = std::max(o.outlier_factor * median, o.outlier_floor_px);
  std::vector<View> kept;
  for (size_t i = 0; i < with_board.size(); ++i) {
    if (s.per_view[i] > limit) {
      result.rejected.push_back(with_board[i].name);
      LogWarning("calibrate: ", with_board[i].name, " reprojects with ", s.per_view[i],
                 " px RMS (median ", median, "); dropped");
    } else {
      kept.push_back(with_board[i]);
    }
  }
  if (!result.rejected.empty() && kept.size() >= 3) s = Solve(kept, board, image_size, flags);
  if (kept.size() < 3) kept = with_board, result.rejected.clear();
  for (const View& v : kept) result.used.push_back(v.name);
  result.rms_px = s.rms;

  // OpenCV puts pixel centres at integers; COLMAP (and facemvs) at +0.5.
  Intrinsics k;
  k.fx = s.k.at<double>(0, 0), k.fy = s.k.at<double>(1, 1);
  k.cx = s.k.at<double>(0, 2) + 0.5, k.cy = s.k.at<double>(1, 2) + 0.5;
  CameraModel model = CameraModel::kFullOpenCV;
  switch (o.model) {
    case CalibrationModel::kPinhole:
      model = CameraModel::kPinhole;
      break;
    case CalibrationModel::kRadial:
      k.k1 = s.dist.at<double>(0), k.k2 = s.dist.at<double>(1);
      model = k.fx == k.fy ? CameraModel::kRadial : CameraModel::kOpenCV;
      break;
    case CalibrationModel::kOpenCV:
      k.k1 = s.dist.at<double>(0), k.k2 = s.dist.at<double>(1);
      k.p1 = s.dist.at<double>(2), k.p2 = s.dist.at<double>(3), k.k3 = s.dist.at<double>(4);
      break;
  }
  result.camera = Camera::Create(model, image_size.width, image_size.height, k);
  return result;
}

}  // namespace facemvs
