#include "facemvs/sfm/sfm.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <limits>
#include <map>
#include <memory>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <set>
#include <sstream>
#include <utility>

#include <nlohmann/json.hpp>

#include "facemvs/core/camera_json.h"
#include "facemvs/core/error.h"
#include "facemvs/core/exif.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/logging.h"
#include "facemvs/core/process.h"
#include "facemvs/core/progress.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/core/statistics.h"
#include "facemvs/face/landmarks.h"
#include "facemvs/morph/landmark_yaw.h"
#include "facemvs/morph/morphable_model.h"

namespace facemvs {
namespace fs = std::filesystem;
namespace {

// An error message that another clause will follow: without its full stop.
std::string WithoutFullStop(std::string message) {
  while (!message.empty() && (message.back() == '.' || message.back() == ' ')) message.pop_back();
  return message;
}

// A stage's error message as a clause of another sentence: without its "sfm: " and its full
// stop.
std::string AsClause(std::string message) {
  if (message.rfind("sfm: ", 0) == 0) message.erase(0, 5);
  return WithoutFullStop(std::move(message));
}

std::string Join(const std::vector<double>& values) {
  std::ostringstream s;
  s.imbue(std::locale::classic());
  s.precision(17);
  for (size_t i = 0; i < values.size(); ++i) s << (i ? "," : "") << values[i];
  return s.str();
}

using SizeGroups = std::map<std::pair<int, int>, std::vector<std::string>>;

// Returns the first photo's size; `groups` lists the written photos' names by size.
cv::Size CopyImages(const SfmOptions& o, const std::vector<std::string>& photos,
                    const std::map<std::string, int>& turns, const std::string& out_dir,
                    bool same_size_required, double* scale, SizeGroups* groups) {
  groups->clear();
  cv::Size size;
  std::string first;
  *scale = 1;
  Progress progress("sfm images", photos.size());
  for (const std::string& photo : photos) {
    cv::Mat image = ReadImage(photo);
    const auto turn = turns.find(fs::path(photo).filename().string());
    if (turn != turns.end()) image = TurnClockwise(image, turn->second);
    if (size.area() == 0) size = image.size(), first = photo;
    if (image.size() != size && same_size_required) {
      ThrowError("Image '", photo, "' is ", image.cols, "x", image.rows, " but '", first, "' is ",
                 size.width, "x", size.height,
                 "; one calibration needs photos of one size (crop or resize them alike).");
    }
    const int long_side = std::max(image.cols, image.rows);
    const std::string target = JoinPath(out_dir, fs::path(photo).filename().string());
    if (long_side > o.max_image_size) {
      const double s = static_cast<double>(o.max_image_size) / long_side;
      cv::Mat resized;
      cv::resize(image, resized,
                 cv::Size(static_cast<int>(std::lround(image.cols * s)),
                          static_cast<int>(std::lround(image.rows * s))),
                 0, 0, cv::INTER_AREA);
      WriteImage(target, resized);
      (*groups)[{resized.cols, resized.rows}].push_back(fs::path(photo).filename().string());
      if (image.size() == size) *scale = s;
    } else {
      WriteImage(target, image);
      (*groups)[{image.cols, image.rows}].push_back(fs::path(photo).filename().string());
    }
    progress.Tick();
  }
  return size;
}

// Copies photos into WORKSPACE/images, resized to max_image_size; returns the common size.
cv::Size PrepareImages(const SfmOptions& o, const std::vector<std::string>& photos,
                       const std::map<std::string, int>& turns, const std::string& out_dir,
                       bool same_size_required, double* scale, SizeGroups* groups) {
  // Written into a staging folder renamed at the end: a bad photo halfway leaves no
  // half-filled images/ folder behind.
  const std::string staging = out_dir + ".partial";
  std::error_code ec;
  fs::remove_all(staging, ec);
  CreateDirs(staging);
  try {
    const cv::Size size = CopyImages(o, photos, turns, staging, same_size_required, scale, groups);
    fs::remove_all(out_dir, ec);
    fs::rename(staging, out_dir);
    return size;
  } catch (...) {
    fs::remove_all(staging, ec);
    throw;
  }
}

// Copies SIFT reads: blurred when the photos are noisy.
std::string PrepareFeatureImages(const SfmOptions& o, const std::vector<std::string>& photos,
                                 const std::string& images, const std::string& work,
                                 SfmSummary* summary) {
  std::vector<double> noise;
  for (size_t i = 0; i < photos.size(); i += std::max<size_t>(1, photos.size() / 8)) {
    noise.push_back(EstimateImageNoise(
        ReadImage(JoinPath(images, fs::path(photos[i]).filename().string()))));
  }
  std::sort(noise.begin(), noise.end());
  summary->estimated_noise = noise[noise.size() / 2];
  double blur = o.feature_blur_px;
  if (blur < 0) blur = summary->estimated_noise > o.feature_noise_threshold ? 1.0 : 0.0;
  summary->feature_blur_px = blur;
  if (blur <= 0) return images;
  LogInfo("sfm: estimated noise ", summary->estimated_noise * 255, "/255; SIFT sees a ", blur,
          " px Gaussian blur of the photos");
  const std::string dir = JoinPath(work, "feature_images");
  CreateDirs(dir);
  for (const std::string& photo : photos) {
    const std::string name = fs::path(photo).filename().string();
    cv::Mat image = ReadImage(JoinPath(images, name));
    cv::GaussianBlur(image, image, cv::Size(0, 0), blur);
    WriteImage(JoinPath(dir, name), image);
  }
  return dir;
}

std::vector<std::string> Concat(std::vector<std::string> a, const std::vector<std::string>& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

// The pairs a look at small grey copies of the photos COLMAP sees selects, as COLMAP's match
// list (one "NAME1 NAME2" line per pair); the photos' masks, where given, apply.
std::string WriteMatchList(const SfmOptions& o, const std::vector<std::string>& names,
                           const std::string& feature_images, const std::string& work,
                           SfmSummary* summary) {
  std::vector<cv::Mat> grays(names.size()), masks;
  const std::string mask_dir = JoinPath(work, "masks");
  if (!o.mask_dir.empty()) masks.resize(names.size());
  for (size_t i = 0; i < names.size(); ++i) {
    const cv::Mat image = ReadImage(JoinPath(feature_images, names[i]));
    if (image.channels() == 3) {
      cv::cvtColor(image, grays[i], cv::COLOR_BGR2GRAY);
    } else {
      grays[i] = image;
    }
    const double s =
        static_cast<double>(o.pair_selection.max_side) / std::max(image.cols, image.rows);
    if (s < 1) cv::resize(grays[i], grays[i], cv::Size(), s, s, cv::INTER_AREA);
    if (!masks.empty()) {
      cv::resize(ReadGrayImage(JoinPath(mask_dir, names[i] + ".png")), masks[i], grays[i].size(), 0,
                 0, cv::INTER_NEAREST);
    }
  }
  const std::vector<ScoredPair> pairs =
      SelectImagePairs(static_cast<int>(names.size()),
                       ScoreImagePairs(grays, masks, o.pair_selection), o.pair_selection);
  std::string text;
  for (const ScoredPair& p : pairs) text += names[p.a] + " " + names[p.b] + "\n";
  const std::string path = JoinPath(work, "match_list.txt");
  WriteFileAtomic(path, text);
  summary->pairs_matched = static_cast<int>(pairs.size());
  LogInfo("sfm: matching ", pairs.size(), " of the ", names.size() * (names.size() - 1) / 2,
          " photo pairs: each photo's ", o.pair_selection.neighbours,
          " best partners by a look at small copies (", path, ")");
  return path;
}

std::string MapperHint(const std::string& log) {
  const std::string text = FileExists(log) ? ReadFileToString(log) : "";
  if (text.find("No good initial image pair") != std::string::npos) {
    return "COLMAP found no good initial image pair";
  }
  return "COLMAP registered no images";
}

}  // namespace

double EstimateImageNoise(const cv::Mat& image) {
  cv::Mat gray;
  if (image.channels() == 3) {
    cv::cvtColor(image, gray, cv::COLOR_BGR2GRAY);
  } else {
    gray = image;
  }
  gray.convertTo(gray, CV_64F, image.depth() == CV_8U ? 1.0 / 255 : 1.0);
  if (gray.rows < 3 || gray.cols < 3) return 0;
  const cv::Mat kernel = (cv::Mat_<double>(3, 3) << 1, -2, 1, -2, 4, -2, 1, -2, 1);
  cv::Mat response;
  cv::filter2D(gray, response, CV_64F, kernel);
  const cv::Rect inner(1, 1, gray.cols - 2, gray.rows - 2);
  const double sum = cv::sum(cv::abs(response(inner)))[0];
  return std::sqrt(M_PI / 2) * sum / (6.0 * inner.area());
}

std::vector<std::string> ListImages(const std::string& dir) {
  if (!DirExists(dir)) ThrowError("Image folder '", dir, "' does not exist.");
  std::vector<std::string> paths;
  for (const auto& entry : fs::directory_iterator(dir)) {
    const std::string ext = FileExtensionLower(entry.path().string());
    if (entry.is_regular_file() && (ext == ".jpg" || ext == ".jpeg" || ext == ".png" ||
                                    ext == ".tif" || ext == ".tiff" || ext == ".bmp")) {
      paths.push_back(entry.path().string());
    }
  }
  std::sort(paths.begin(), paths.end());
  return paths;
}

void SfmOptions::Check() const {
  if (init != "auto" && init != "colmap" && init != "landmarks") {
    ThrowError("--init must be auto, colmap or landmarks, not '", init, "'.");
  }
  // Bad face-aware options are refused before COLMAP runs, not turned into a fallback.
  if (init == "landmarks" || (init == "auto" && !face.model_path.empty())) face.Check();
  if (images_dir.empty()) ThrowError("sfm needs --images.");
  if (workspace.empty()) ThrowError("sfm needs --workspace.");
  if (sequential_overlap < 1) ThrowError("The sequential matcher's overlap must be at least 1.");
  if (matcher != "auto" && matcher != "exhaustive" && matcher != "sequential" &&
      matcher != "pairs") {
    ThrowError("--matcher must be auto, exhaustive, sequential or pairs (got '", matcher, "').");
  }
  if (!(max_center_spread > 2)) ThrowError("SfmOptions::max_center_spread must exceed 2.");
  if (!(min_focal_ratio > 0 && min_focal_ratio < max_focal_ratio)) {
    ThrowError(
        "--min-focal-ratio must be positive and below --max-focal-ratio (focal length "
        "over the longer side, e.g. 0.3 and 6).");
  }
  if (exhaustive_max_photos < 2) {
    ThrowError("--exhaustive-max-photos must be at least 2 (auto matches every pair up to it).");
  }
  pair_selection.Check();
  if (max_image_size < 64) ThrowError("--max-image-size must be at least 64 pixels.");
  if (max_features < 100) ThrowError("--max-features must be at least 100.");
  if (!(max_view_disagreement_deg > 0)) {
    ThrowError("The largest pose disagreement kept must be positive, in degrees.");
  }
  if (!(sift_peak_threshold > 0) || !(affine_peak_threshold > 0)) {
    ThrowError("The SIFT peak thresholds must be positive.");
  }
  if (two_view_tracks != "auto" && two_view_tracks != "keep" && two_view_tracks != "ignore") {
    ThrowError("--two-view-tracks must be auto, keep or ignore (got '", two_view_tracks, "').");
  }
  if (features != "auto" && features != "sift" && features != "affine") {
    ThrowError("--features must be auto, sift or affine (got '", features, "').");
  }
  if (!(face_first_min_step_deg >= 0 && face_first_min_step_deg < 180)) {
    ThrowError("--face-first-step must be 0 (off) to 180 degrees.");
  }
}

// The orientations of each model's views by name, and the names both hold.
static std::vector<std::string> CommonOrientations(const SparseModel& a, const SparseModel& b,
                                                   std::map<std::string, Eigen::Quaterniond>* ra,
                                                   std::map<std::string, Eigen::Quaterniond>* rb) {
  for (const auto& [id, image] : a.images) (*ra)[image.name] = image.cam_from_world.rotation;
  for (const auto& [id, image] : b.images) (*rb)[image.name] = image.cam_from_world.rotation;
  std::vector<std::string> common;
  for (const auto& [name, q] : *ra) {
    if (rb->count(name)) common.push_back(name);
  }
  return common;
}

// Median over the pairs of views both models hold of the angle between their relative
// rotations (0 when they share fewer than two views): whether two reconstructions agree.
double RelativeRotationDisagreementDeg(const SparseModel& a, const SparseModel& b) {
  std::map<std::string, Eigen::Quaterniond> ra, rb;
  const std::vector<std::string> common = CommonOrientations(a, b, &ra, &rb);
  std::vector<double> angles;
  for (size_t i = 0; i < common.size(); ++i) {
    for (size_t j = i + 1; j < common.size(); ++j) {
      const Eigen::Quaterniond qa = ra[common[j]] * ra[common[i]].inverse();
      const Eigen::Quaterniond qb = rb[common[j]] * rb[common[i]].inverse();
      angles.push_back(qa.angularDistance(qb) * 180 / M_PI);
    }
  }
  if (angles.empty()) return 0;
  std::nth_element(angles.begin(), angles.begin() + angles.size() / 2, angles.end());
  return angles[angles.size() / 2];
}

std::map<std::string, double> ViewRotationDisagreementsDeg(const SparseModel& a,
                                                           const SparseModel& b) {
  std::map<std::string, Eigen::Quaterniond> ra, rb;
  const std::vector<std::string> common = CommonOrientations(a, b, &ra, &rb);
  std::map<std::string, double> best;
  if (common.size() < 2) return best;
  // The frames differ by a rotation: each common view proposes one (its two orientations'
  // difference); the proposal most views agree with (lowest median) aligns the models.
  double best_median = std::numeric_limits<double>::infinity();
  for (const std::string& ref : common) {
    const Eigen::Quaterniond b_from_a = rb[ref].inverse() * ra[ref];
    std::map<std::string, double> angles;
    std::vector<double> sorted;
    for (const std::string& n : common) {
      sorted.push_back(angles[n] = ra[n].angularDistance(rb[n] * b_from_a) * 180 / M_PI);
    }
    std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
    const double median = sorted[sorted.size() / 2];
    if (median < best_median) best_median = median, best = std::move(angles);
  }
  return best;
}

ViewDisagreement WorstViewRotationDisagreement(const SparseModel& a, const SparseModel& b) {
  const std::map<std::string, double> angles = ViewRotationDisagreementsDeg(a, b);
  ViewDisagreement worst;
  for (const auto& [name, deg] : angles) {
    if (worst.view.empty() || deg > worst.deg) worst.deg = deg, worst.view = name;
  }
  worst.common = static_cast<int>(angles.size());
  if (worst.common == 0) {
    std::map<std::string, Eigen::Quaterniond> ra, rb;
    worst.common = static_cast<int>(CommonOrientations(a, b, &ra, &rb).size());
  }
  return worst;
}

// The median step (degrees) between photos neighbouring in their faces' yaw; 0 with fewer
// than 3 faces or a model without a 68-landmark list (COLMAP then runs first, as before; the
// face-aware recovery says what is wrong with the model if it is needed).
static double MedianFaceStepDeg(const PhotoScreen& screen, const std::string& model_path) {
  if (screen.faces.size() < 3) return 0;
  MorphableModelOptions mo;
  mo.max_identity_modes = 0;
  mo.max_expression_modes = 0;
  const MorphableModel model = LoadMorphableModel(model_path, mo);
  if (model.landmarks_ibug68.size() != kNumLandmarks) return 0;
  const LandmarkYaw yaw(model);
  std::vector<double> yaws;
  for (const auto& [name, face] : screen.faces) {
    double deg = 0;
    if (yaw.Estimate(face.points, face.size.width, face.size.height, &deg)) yaws.push_back(deg);
  }
  if (yaws.size() < 3) return 0;
  std::sort(yaws.begin(), yaws.end());
  std::vector<double> steps;
  for (size_t k = 1; k < yaws.size(); ++k) steps.push_back(yaws[k] - yaws[k - 1]);
  std::nth_element(steps.begin(), steps.begin() + steps.size() / 2, steps.end());
  return steps[steps.size() / 2];
}

std::map<std::string, std::string> DropFarOffViews(double max_spread, SparseModel* model) {
  std::map<std::string, std::string> dropped;
  if (model->images.size() < 4) return dropped;
  std::vector<Eigen::Vector3d> centers;
  for (const auto& [id, image] : model->images) centers.push_back(image.ProjectionCenter());
  Eigen::Vector3d middle;
  for (int k = 0; k < 3; ++k) {
    std::vector<double> c;
    for (const Eigen::Vector3d& x : centers) c.push_back(x[k]);
    middle[k] = Median(c);
  }
  std::vector<double> distances;
  for (const Eigen::Vector3d& x : centers) distances.push_back((x - middle).norm());
  const double spread = Median(distances);
  if (!(spread > 0)) return dropped;
  std::set<int> ids;
  size_t i = 0;
  for (const auto& [id, image] : model->images) {
    const double ratio = distances[i++] / spread;
    if (ratio <= max_spread) continue;
    ids.insert(id);
    dropped[image.name] =
        StrCat("COLMAP placed it ",
               ratio < 1000 ? std::to_string(static_cast<int>(std::round(ratio))) : "over 1,000",
               " times further from the others' centre than they are");
  }
  RemoveImages(ids, model);
  return dropped;
}

std::string ResolveMatcher(const SfmOptions& o, const std::vector<std::string>& names) {
  std::string matcher = o.matcher;
  if (matcher == "auto") {
    matcher = static_cast<int>(names.size()) > o.exhaustive_max_photos ? "pairs" : "exhaustive";
  }
  if (matcher == "pairs" && std::any_of(names.begin(), names.end(), [](const std::string& name) {
        return name.find(' ') != std::string::npos;
      })) {
    LogWarning(
        "sfm: some photo names hold spaces, which COLMAP's match list cannot; every pair is "
        "matched instead");
    matcher = "exhaustive";
  }
  return matcher;
}

SfmSummary RunSfm(const SfmOptions& o) {
  o.Check();
  const auto start = std::chrono::steady_clock::now();
  if (o.init != "landmarks" && FindOnPath(o.colmap).empty()) {
    ThrowError("sfm: COLMAP ('", o.colmap, "') is not on PATH; install the Debian package colmap ",
               "(scripts/setup.sh) or import known cameras with 'facemvs import'.");
  }
  const std::vector<std::string> listed = ListImages(o.images_dir);
  if (listed.size() < 3) {
    ThrowError("sfm: '", o.images_dir, "' holds ", listed.size(),
               " images; structure from motion needs at least 3 overlapping photos (40-60 are "
               "best).");
  }
  // Photos as they come: duplicates and blurred photos out, turned ones turned back.
  std::unique_ptr<LandmarkDetector> detector;
  if (!o.face.model_path.empty() && o.screen.detect_orientation) {
    LandmarkDetectorOptions d;
    d.max_upsample = 0;
    detector = std::make_unique<LandmarkDetector>(d);
  }
  const PhotoScreen screen = ScreenPhotos(listed, o.screen, detector.get());
  detector.reset();
  const std::vector<std::string>& photos = screen.kept;
  std::vector<std::string> names;  // the photos' file names, as COLMAP and the report know them
  for (const std::string& photo : photos) names.push_back(fs::path(photo).filename().string());
  if (photos.size() < 3) {
    ThrowError("sfm: only ", photos.size(), " of the ", listed.size(), " photos in '", o.images_dir,
               "' are usable (", screen.dropped.size(),
               " duplicates or blurred); structure from motion needs at least 3.");
  }
  const bool calibrated = !o.camera_json.empty();
  Camera camera;
  if (calibrated) camera = ReadCameraJson(o.camera_json);

  EnsureWritableDir(o.workspace);
  const std::string images = JoinPath(o.workspace, "images");
  const std::string logs = JoinPath(o.workspace, "logs");
  const std::string work = JoinPath(o.workspace, "colmap");
  std::error_code ec;
  fs::remove_all(work, ec);
  CreateDirs(logs);
  CreateDirs(JoinPath(work, "models"));
  double scale = 1;
  SizeGroups size_groups;
  const cv::Size size =
      PrepareImages(o, photos, screen.rotation_deg, images, calibrated, &scale, &size_groups);
  // Photos of several sizes (two phones, some cropped or resized): one camera per size, since
  // COLMAP's one shared camera takes the first photo's size and the others then fail to
  // register (6 of 16), and a camera per photo leaves small captures unconstrained.
  if (size_groups.size() > 1) {
    LogWarning("sfm: the photos come in ", size_groups.size(),
               " sizes; each size gets its own camera intrinsics");
  }
  if (calibrated) {
    if (camera.width != size.width || camera.height != size.height) {
      ThrowError("sfm: the calibration '", o.camera_json, "' is for ", camera.width, "x",
                 camera.height, " images but the photos are ", size.width, "x", size.height,
                 "; calibrate with photos of the same size.");
    }
    if (scale != 1) {
      const cv::Mat first = ReadImage(JoinPath(images, fs::path(photos[0]).filename().string()));
      camera = ResizeCamera(camera, first.cols, first.rows);
    }
  }

  SfmSummary summary;
  summary.images = static_cast<int>(photos.size());
  // The lens's focal length from the originals' Exif (the copies carry none).
  ExifFocal exif;
  if (!calibrated && o.use_exif_focal) {
    exif = CommonExifFocal(photos, &summary.exif_note);
    summary.exif_focal_35mm = exif.focal_35mm;
    if (exif.Known()) {
      LogInfo("sfm: the photos' Exif records a ", exif.focal_35mm,
              " mm lens (35 mm equivalent): COLMAP and the face-aware recovery start from it");
    }
  }
  summary.left_out = screen.dropped;
  summary.turned_deg = screen.rotation_deg;
  std::string mapper_log;
  // Selected once: the affine features' run matches the same pairs.
  std::string match_list;
  int pairs_selected = 0;
  // Where the photos stand far apart, COLMAP's bundle adjustment lets the focal length drift
  // with the radial distortion: 10 realistic photos of the scan 20 degrees apart, Exif's
  // 48 mm (1 % long) or the face's focal length as the start, it ended 2.0-2.8 % short with
  // k1 -0.01 to -0.02 (truth 0), the ends of the arc turned 0.4-0.6 degrees. The face-aware
  // recovery's focal length, which the 3D landmarks' metric shape holds (that capture: 0.1 %
  // long), is then held fixed: the same matches gave k1 -0.002 and a rotation median of
  // 0.09 degrees. Set, when so, before COLMAP first runs.
  double face_focal_px = 0;
  // The faces put neighbouring photos further apart than face_first_min_step_deg.
  bool photos_far_apart = false;
  const auto keeps_two_view = [&](bool affine) {
    return o.two_view_tracks == "keep" ||
           (o.two_view_tracks == "auto" && (affine || photos_far_apart));
  };
  const auto run_colmap = [&](bool affine) -> SparseModel {
    const std::string feature_images = PrepareFeatureImages(o, photos, images, work, &summary);
    const std::string database = JoinPath(work, "database.db");
    fs::remove(database, ec);
    fs::remove_all(JoinPath(work, "models"), ec);
    CreateDirs(JoinPath(work, "models"));
    const auto run = [&](const std::string& step, std::vector<std::string> args) {
      const std::string log = JoinPath(logs, "colmap_" + step + ".log");
      fs::remove(log, ec);
      LogInfo("sfm: colmap ", step, " (log: ", log, ")");
      args.insert(args.begin(), {o.colmap, step});
      ProcessOptions process;
      process.log_path = log;
      const int status = RunProcess(args, process);
      if (status != 0 && step == "mapper") {
        ThrowError("sfm: ", MapperHint(log), "; none of the ", photos.size(), " photos in '",
                   o.images_dir, "' registered (log: ", log,
                   "); try more overlapping views (every 10-15 degrees), a calibration (--camera), "
                   "diffuse light, or a textured background.");
      }
      if (status != 0) {
        ThrowError("sfm: 'colmap ", step, "' failed with status ", status, "; see ", log, ".");
      }
      return log;
    };
    const std::string threads = std::to_string(o.num_threads);
    std::vector<std::string> extract = {
        "--database_path",
        database,
        "--image_path",
        feature_images,
        "--ImageReader.single_camera",
        "1",
        "--SiftExtraction.use_gpu",
        "0",
        "--SiftExtraction.num_threads",
        threads,
        "--SiftExtraction.max_image_size",
        std::to_string(o.max_image_size),
        "--SiftExtraction.max_num_features",
        std::to_string(o.max_features),
        "--SiftExtraction.peak_threshold",
        std::to_string(affine ? o.affine_peak_threshold : o.sift_peak_threshold),
        "--SiftExtraction.estimate_affine_shape",
        affine ? "1" : "0",
        "--SiftExtraction.domain_size_pooling",
        affine ? "1" : "0"};
    if (calibrated) {
      extract.insert(extract.end(), {"--ImageReader.camera_model", CameraModelName(camera.model),
                                     "--ImageReader.camera_params", Join(camera.params)});
    } else {
      extract.insert(extract.end(), {"--ImageReader.camera_model", "SIMPLE_RADIAL"});
    }
    // COLMAP takes given parameters as a prior focal length (the face's, else Exif's); per size,
    // since it is in pixels.
    const auto with_focal = [&](std::vector<std::string> args, const std::pair<int, int>& wh) {
      if (face_focal_px > 0) {
        args.insert(args.end(), {"--ImageReader.camera_params",
                                 Join({face_focal_px, wh.first / 2.0, wh.second / 2.0, 0.0})});
      } else if (exif.Known()) {
        args.insert(args.end(),
                    {"--ImageReader.camera_params", Join({exif.FocalPixels(wh.first, wh.second),
                                                          wh.first / 2.0, wh.second / 2.0, 0.0})});
      }
      return args;
    };
    if (!o.mask_dir.empty()) {
      // COLMAP wants NAME.ext.png beside each image name, at the images' size.
      const std::string masks = JoinPath(work, "masks");
      CreateDirs(masks);
      for (const std::string& name : names) {
        std::string mask_path = JoinPath(o.mask_dir, FileStem(name) + ".png");
        if (!FileExists(mask_path)) mask_path = JoinPath(o.mask_dir, name + ".png");
        if (!FileExists(mask_path)) {
          ThrowError("sfm: no mask for '", name, "' in '", o.mask_dir, "' (expected ",
                     FileStem(name), ".png).");
        }
        cv::Mat mask = ReadGrayImage(mask_path);
        const cv::Mat image = ReadImage(JoinPath(feature_images, name));
        if (mask.size() != image.size()) {
          cv::resize(mask, mask, image.size(), 0, 0, cv::INTER_NEAREST);
        }
        WriteImage(JoinPath(masks, name + ".png"), mask);
      }
      extract.insert(extract.end(), {"--ImageReader.mask_path", masks});
    }
    if (size_groups.size() > 1) {
      // One extraction per size: each adds one shared camera to the database.
      int k = 0;
      for (const auto& [wh, sized] : size_groups) {
        const std::string list = JoinPath(work, "image_list_" + std::to_string(k++) + ".txt");
        std::string text;
        for (const auto& n : sized) text += n + "\n";
        WriteFileAtomic(list, text);
        std::vector<std::string> group = with_focal(extract, wh);
        group.insert(group.end(), {"--image_list_path", list});
        run("feature_extractor", group);
      }
    } else {
      run("feature_extractor", with_focal(extract, size_groups.begin()->first));
    }
    std::vector<std::string> match = {"--database_path",
                                      database,
                                      "--SiftMatching.use_gpu",
                                      "0",
                                      "--SiftMatching.num_threads",
                                      threads,
                                      "--SiftMatching.guided_matching",
                                      affine ? "1" : "0"};
    const int n = static_cast<int>(photos.size());
    // Resolved once: the affine features' rerun matches the same way (and warns no second time).
    if (summary.matcher.empty()) summary.matcher = ResolveMatcher(o, names);
    summary.pairs_matched = summary.matcher == "sequential" ? 0 : n * (n - 1) / 2;
    if (summary.matcher == "pairs") {
      if (match_list.empty()) {
        match_list = WriteMatchList(o, names, feature_images, work, &summary);
        pairs_selected = summary.pairs_matched;
      } else {
        summary.pairs_matched = pairs_selected;
      }
      run("matches_importer",
          Concat(match, {"--match_list_path", match_list, "--match_type", "pairs"}));
    } else if (summary.matcher == "sequential") {
      run("sequential_matcher",
          Concat(match,
                 {"--SequentialMatching.overlap", std::to_string(o.sequential_overlap),
                  "--SequentialMatching.quadratic_overlap", o.sequential_quadratic ? "1" : "0"}));
    } else {
      run("exhaustive_matcher", match);
    }
    std::vector<std::string> mapper = {"--database_path",
                                       database,
                                       "--image_path",
                                       images,
                                       "--output_path",
                                       JoinPath(work, "models"),
                                       "--Mapper.num_threads",
                                       threads,
                                       "--Mapper.init_min_num_inliers",
                                       std::to_string(o.init_min_num_inliers),
                                       "--Mapper.init_min_tri_angle",
                                       std::to_string(o.init_min_tri_angle_deg),
                                       "--Mapper.min_focal_length_ratio",
                                       std::to_string(o.min_focal_ratio),
                                       "--Mapper.max_focal_length_ratio",
                                       std::to_string(o.max_focal_ratio)};
    mapper.insert(mapper.end(),
                  {"--Mapper.tri_ignore_two_view_tracks", keeps_two_view(affine) ? "0" : "1"});
    if (!calibrated && face_focal_px > 0) {
      mapper.insert(mapper.end(), {"--Mapper.ba_refine_focal_length", "0"});
    }
    if (calibrated) {
      mapper.insert(mapper.end(),
                    {"--Mapper.ba_refine_focal_length", "0", "--Mapper.ba_refine_principal_point",
                     "0", "--Mapper.ba_refine_extra_params", "0"});
    }
    mapper_log = run("mapper", mapper);

    // The largest model, as text.
    SparseModel best;
    for (const auto& entry : fs::directory_iterator(JoinPath(work, "models"))) {
      if (!entry.is_directory()) continue;
      const std::string text = JoinPath(work, "text_" + entry.path().filename().string());
      CreateDirs(text);
      run("model_converter",
          {"--input_path", entry.path().string(), "--output_path", text, "--output_type", "TXT"});
      SparseModel model = ReadSparseModelText(text);
      ++summary.models;
      if (model.images.size() > best.images.size()) best = std::move(model);
    }
    if (best.images.empty()) {
      ThrowError("sfm: ", MapperHint(mapper_log), " for the ", photos.size(), " photos in '",
                 o.images_dir, "' (log: ", mapper_log,
                 "); try more overlapping views (every 10-15 degrees), a calibration (--camera), "
                 "diffuse light, or a textured background.");
    }
    if (summary.models > 1) {
      LogWarning("sfm: COLMAP produced ", summary.models, " separate models; kept the largest (",
                 best.images.size(), " images)");
    }
    for (const auto& [name, why] : DropFarOffViews(o.max_center_spread, &best)) {
      LogWarning("sfm: ", name, ": ", why, "; its pose is dropped");
      summary.misplaced[name] = why;
    }
    return best;
  };
  const bool face_possible = !o.face.model_path.empty();
  SparseModel best;
  bool face_ran = false;
  const auto register_faces = [&]() {
    face_ran = true;
    FaceSfmOptions face = o.face;
    face.threads = o.num_threads;
    if (exif.Known()) {
      const auto& [w, h] = size_groups.begin()->first;
      face.focal_guess = exif.FocalPixels(w, h) / std::max(w, h);
    }
    SparseModel recovered =
        RecoverCamerasFromFace(images, names, calibrated ? &camera : nullptr, face, &summary.face);
    LogInfo("sfm: face-aware recovery registered ", recovered.images.size(), " of ", photos.size(),
            " photos (", summary.face.from_landmarks.size(), " from landmarks, ",
            summary.face.from_features.size(), " from features)");
    return recovered;
  };
  const auto keep_faces = [&](SparseModel recovered) {
    best = std::move(recovered);
    summary.method = "landmarks";
    summary.source.clear();
    for (const auto& n : summary.face.from_landmarks) summary.source[n] = "landmarks";
    for (const auto& n : summary.face.from_features) summary.source[n] = "features";
  };
  // Order of trust: COLMAP with SIFT; where it leaves photos, the face (landmark poses and
  // the 3DMM); where that leaves photos too, COLMAP with affine features, kept when it
  // registers more and agrees with the face's poses.
  const auto keep_colmap = [&]() {
    summary.source.clear();
    for (const auto& [id, image] : best.images) summary.source[image.name] = "colmap";
    summary.colmap_registered = static_cast<int>(best.images.size());
  };
  std::string failure;
  SparseModel recovered;
  bool recovered_tried = false;
  std::string face_error;
  if (o.init == "auto" && face_possible && o.face_first_min_step_deg > 0) {
    summary.face_step_deg = MedianFaceStepDeg(screen, o.face.model_path);
    photos_far_apart = summary.face_step_deg > o.face_first_min_step_deg;
    if (summary.face_step_deg > 0) {
      LogInfo("sfm: the faces put neighbouring photos ", std::round(summary.face_step_deg),
              " degrees apart (median)",
              photos_far_apart
                  ? "; COLMAP's mapper needs 10-15, so the face-aware recovery runs first"
                  : "");
    }
    if (photos_far_apart) {
      recovered_tried = true;
      try {
        recovered = register_faces();
      } catch (const Error& e) {
        face_error = e.what();
        LogWarning(face_error, "; COLMAP next");
      }
      // Views that only their landmarks place are up to a degree off (10 realistic photos of
      // the scan, seeds 5 and 7, four so: 0.63 and 0.57 degrees median), so COLMAP still runs.
      const auto& landmarks_only = summary.face.landmarks_only;
      if (recovered.images.size() == photos.size() && landmarks_only.empty()) {
        summary.colmap_skipped =
            StrCat("the faces put neighbouring photos ", std::round(summary.face_step_deg),
                   " degrees apart and the face-aware recovery registered every photo");
        keep_faces(recovered);
      } else if (recovered.images.size() == photos.size()) {
        LogInfo("sfm: the face-aware recovery registered every photo, but ",
                landmarks_only.size(), " (", landmarks_only.front(),
                landmarks_only.size() > 1 ? ", ..." : "",
                ") only by their landmarks, which their features could not confirm; COLMAP next");
      }
      // Of at least half the photos, some placed by their features (10 realistic photos of the
      // scan, seed 6: 8 placed, 0.3 % short; COLMAP's own 1.0 % short, 0.22 -> 0.11 degrees).
      if (summary.colmap_skipped.empty() && !calibrated && o.face_focal_when_wide &&
          size_groups.size() == 1 && 2 * recovered.images.size() >= photos.size() &&
          !summary.face.from_features.empty() && summary.face.focal_px > 0) {
        face_focal_px = summary.face.focal_px;
        LogInfo("sfm: COLMAP holds the face-aware recovery's focal length (",
                std::round(face_focal_px), " px): from photos this far apart it would drift");
      }
    }
  }
  const bool colmap_ran = o.init != "landmarks" && summary.colmap_skipped.empty();
  if (colmap_ran) {
    // SIFT's mapper registers nothing with the photos this far apart (see
    // face_first_min_step_deg): 10 realistic photos of the scan spent 110 s finding so.
    const bool affine_first = o.features == "affine" || (o.features == "auto" && photos_far_apart);
    if (affine_first && o.features == "auto") {
      LogInfo("sfm: COLMAP with affine-adapted DSP-SIFT, the photos standing far apart");
    }
    try {
      best = run_colmap(affine_first);
      summary.features = affine_first ? "affine" : "sift";
    } catch (const Error& e) {
      failure = e.what();
    }
    if (best.images.empty() && (o.init != "auto" || !face_possible) && o.features != "auto") {
      ThrowError(failure);
    }
    keep_colmap();
  }
  if (o.init == "landmarks" ||
      (colmap_ran && o.init == "auto" && face_possible && best.images.size() < photos.size())) {
    if (!failure.empty()) {
      summary.colmap_failure = failure;
      LogWarning("sfm: COLMAP registered no photo (", AsClause(failure),
                 recovered_tried ? "); the face-aware recovery's photos are kept"
                                 : "); recovering the cameras from the face instead");
    }
    // Both ways failed: say why COLMAP did, then why the face could not help.
    const auto neither = [&](const std::string& face) {
      ThrowError(WithoutFullStop(failure), "; nor could the face-aware recovery: ", AsClause(face),
                 ".");
    };
    if (!recovered_tried) {
      try {
        recovered = register_faces();
      } catch (const Error& e) {
        if (!best.images.empty() || failure.empty()) throw;
        neither(e.what());
      }
    } else if (recovered.images.empty() && best.images.empty() && !failure.empty()) {
      neither(face_error);
    }
    if (recovered.images.size() > best.images.size()) {
      const ViewDisagreement d = WorstViewRotationDisagreement(best, recovered);
      if (d.deg <= o.max_view_disagreement_deg) {
        keep_faces(recovered);
      } else {
        summary.face_rejected =
            StrCat("the face-aware recovery registered ", recovered.images.size(), " photos, but ",
                   d.view, " is ", std::round(d.deg * 10) / 10, " degrees off COLMAP's pose of it");
        LogWarning("sfm: ", summary.face_rejected, "; kept COLMAP's ", best.images.size(),
                   " photos");
      }
    }
  }
  // The face's poses are kept with some by landmarks alone: COLMAP's of as many are better.
  const auto face_kept_weak = [&]() {
    return summary.method == "landmarks" && !summary.face.landmarks_only.empty();
  };
  const bool face_weak = face_kept_weak();
  if (colmap_ran && o.features == "auto" && summary.features != "affine" &&
      (best.images.size() < photos.size() || face_weak)) {
    LogInfo("sfm: ", best.images.size(), " of ", photos.size(), " photos registered",
            face_weak ? StrCat(", ", summary.face.landmarks_only.size(), " by landmarks alone")
                      : std::string(),
            "; COLMAP again with affine-adapted DSP-SIFT");
    summary.models = 0;
    try {
      SparseModel second = run_colmap(true);
      // Checked against the face's poses, or COLMAP's own when those were not kept.
      const double disagreement =
          RelativeRotationDisagreementDeg(second, summary.face_rejected.empty() ? recovered : best);
      const bool more = second.images.size() > best.images.size() ||
                        (face_weak && second.images.size() == best.images.size());
      if (more && disagreement <= o.max_view_disagreement_deg) {
        best = std::move(second);
        summary.features = "affine";
        summary.method = "colmap";
        keep_colmap();
        failure.clear();
      } else if (disagreement > o.max_view_disagreement_deg) {
        LogWarning("sfm: COLMAP with affine features registered ", second.images.size(),
                   " photos, but its poses disagree with the face's by ", disagreement,
                   " degrees; kept the face's");
      }
    } catch (const Error& e) {
      if (failure.empty()) failure = e.what();
    }
  }
  if (best.images.empty()) {
    ThrowError(failure.empty() ? std::string("sfm: no photo could be registered") : failure);
  }
  if (face_kept_weak()) {
    std::string views;
    for (const auto& n : summary.face.landmarks_only) views += (views.empty() ? "" : ", ") + n;
    const bool one = summary.face.landmarks_only.size() == 1;
    LogWarning("sfm: ", views, one ? " has a pose" : " have poses",
               " from the face's landmarks alone (a degree or so off): no other photo shares "
               "enough features with ", one ? "it" : "them", "; add photos between the "
               "neighbours (every 10-15 degrees) to place ", one ? "it" : "them",
               " by features.");
  }
  std::map<std::string, bool> registered;
  for (const auto& [id, image] : best.images) registered[image.name] = true;
  for (const std::string& name : names) {
    if (!registered.count(name)) summary.unregistered.push_back(name);
  }
  summary.registered = static_cast<int>(best.images.size());
  // A photo taken twice: the copy takes its twin's camera, or has none with it.
  for (const auto& [copy, twin] : screen.duplicate_of) {
    summary.left_out.erase(copy);
    if (registered.count(twin)) {
      summary.duplicates[copy] = twin;
    } else {
      summary.unregistered.push_back(copy);
    }
  }
  summary.two_view_tracks =
      summary.method == "colmap" && keeps_two_view(summary.features == "affine");
  summary.focal_from_face = summary.method == "colmap" && face_focal_px > 0;
  double error = 0, track = 0;
  for (const auto& [id, p] : best.points3D) {
    error += p.error;
    track += static_cast<double>(p.track.size());
  }
  summary.points = static_cast<int>(best.points3D.size());
  if (summary.points > 0) {
    summary.mean_reprojection_error_px = error / summary.points;
    summary.mean_track_length = track / summary.points;
  }
  WriteSparseModelText(best, JoinPath(o.workspace, "sparse"));
  WriteDuplicates(summary.duplicates, o.workspace);
  if (!summary.duplicates.empty()) {
    std::string list;
    for (const auto& [copy, twin] : summary.duplicates) {
      list += StrCat(list.empty() ? "" : ", ", copy, " (", twin, ")");
    }
    const bool one = summary.duplicates.size() == 1;
    LogInfo("sfm: ", summary.duplicates.size(), one ? " photo is" : " photos are",
            " the same photo as a registered one and ", one ? "takes its" : "take their",
            " camera (the dense stages use each photo once): ", list);
  }
  if (!summary.unregistered.empty()) {
    // Each photo with what it lacked, from the last method that tried it, then what to do.
    std::string names;
    for (const std::string& n : summary.unregistered) {
      std::string why;
      if (const auto d = screen.duplicate_of.find(n); d != screen.duplicate_of.end()) {
        why = StrCat("the same photo as '", d->second, "', which did not register");
      } else if (const auto m = summary.misplaced.find(n); m != summary.misplaced.end()) {
        why = m->second;
      } else if (const auto f = summary.face.why_unregistered.find(n);
                 f != summary.face.why_unregistered.end()) {
        why = colmap_ran ? StrCat("COLMAP could not place it; ", f->second) : f->second;
      } else if (face_ran && summary.method == "colmap") {
        why = summary.face.seconds > 0
                  ? "COLMAP could not place it, and the face-aware recovery's poses were not kept"
                  : "COLMAP could not place it, nor could the face-aware recovery";
      } else {
        why = face_possible ? "COLMAP could not place it"
                            : "COLMAP could not place it (no face model to try its landmarks)";
      }
      summary.why_unregistered[n] = why;
      names += StrCat(names.empty() ? "" : "; ", n, " (", why, ")");
    }
    LogWarning("sfm: ", summary.unregistered.size(), " of ",
               photos.size() + screen.duplicate_of.size(), " photos did not register: ", names,
               mapper_log.empty() ? std::string() : StrCat(" (COLMAP's log: ", mapper_log, ")"),
               summary.unregistered.size() == 1
                   ? "; add photos between it and its neighbouring viewpoints (10-15 degrees "
                     "apart), retake it if it is blurred, or remove it from the folder."
                   : "; add photos between each and its neighbouring viewpoints (10-15 degrees "
                     "apart), retake any that is blurred, or remove them from the folder.");
  }
  summary.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return summary;
}

std::map<std::string, std::string> ReadDuplicates(const std::string& workspace) {
  const std::string path = JoinPath(workspace, kDuplicatesFile);
  std::map<std::string, std::string> duplicates;
  if (!FileExists(path)) return duplicates;
  nlohmann::json json;
  try {
    json = nlohmann::json::parse(ReadFileToString(path));
    for (const auto& [copy, twin] : json.at("duplicates").items()) {
      duplicates[copy] = twin.get<std::string>();
    }
  } catch (const nlohmann::json::exception& e) {
    ThrowError("'", path, "' is not a list of duplicate photos (", e.what(),
               "); run sfm again to rewrite it.");
  }
  return duplicates;
}

void WriteDuplicates(const std::map<std::string, std::string>& duplicates,
                     const std::string& workspace) {
  const std::string path = JoinPath(workspace, kDuplicatesFile);
  std::error_code ec;
  if (duplicates.empty()) {
    fs::remove(path, ec);
    return;
  }
  const nlohmann::json json = {{"duplicates", duplicates}};
  WriteFileAtomic(path, json.dump(2) + "\n");
}

int AddDuplicates(const std::map<std::string, std::string>& duplicates, SparseModel* model) {
  std::map<std::string, const Image*> by_name;
  for (const auto& [id, image] : model->images) by_name[image.name] = &image;
  int next_id = model->images.empty() ? 1 : model->images.rbegin()->first + 1;
  std::vector<Image> copies;
  for (const auto& [copy, twin] : duplicates) {
    const auto t = by_name.find(twin);
    if (t == by_name.end() || by_name.count(copy)) continue;
    Image image;
    image.image_id = next_id++;
    image.name = copy;
    image.camera_id = t->second->camera_id;
    image.cam_from_world = t->second->cam_from_world;
    copies.push_back(image);
  }
  for (Image& image : copies) model->images[image.image_id] = std::move(image);
  return static_cast<int>(copies.size());
}

}  // namespace facemvs
