#include "facemvs/video/keyframes.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <deque>
#include <filesystem>
#include <functional>
#include <mutex>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>
#include <set>
#include <thread>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/logging.h"
#include "facemvs/core/progress.h"
#include "facemvs/core/statistics.h"
#include "facemvs/face/landmarks.h"
#include "facemvs/morph/landmark_yaw.h"
#include "facemvs/morph/morphable_model.h"

namespace facemvs {
namespace fs = std::filesystem;

void KeyframeOptions::Check() const {
  if (frames < 3) ThrowError("--frames must be at least 3, not ", frames, ".");
  if (analysis_size < 160) ThrowError("The analysis size must be at least 160 px.");
  if (!(blur_window_s > 0) || !(neighbourhood_s > 0)) ThrowError("Frame windows must be positive.");
  if (!(blur_min_ratio >= 0 && blur_min_ratio < 1)) ThrowError("The blur ratio must be in [0, 1).");
  if (!(position_tolerance > 0 && position_tolerance <= 0.5)) {
    ThrowError("The keyframe position tolerance must be in (0, 0.5].");
  }
  if (face_every_s < 0) ThrowError("The face detector interval must not be negative.");
  if (min_frames < 2) ThrowError("A capture needs at least 2 frames.");
}

void FramesStageOptions::Check() const {
  keyframes.Check();
  if (video_path.empty()) ThrowError("The frames stage needs a video.");
  if (out_dir.empty() || frames_json.empty())
    ThrowError("The frames stage needs an output folder.");
  if (jpeg_quality < 50 || jpeg_quality > 100) ThrowError("JPEG quality must be in [50, 100].");
}

std::string KeyframeName(int64_t index) {
  char name[32];
  std::snprintf(name, sizeof(name), "frame_%06lld.jpg", static_cast<long long>(index));
  return name;
}

struct FaceYaw::Impl {
  std::unique_ptr<LandmarkDetector> detector;
  std::unique_ptr<LandmarkYaw> yaw;
};

FaceYaw::FaceYaw(const std::string& model_path) : impl_(std::make_unique<Impl>()) {
  MorphableModelOptions mo;
  mo.max_identity_modes = 0;
  mo.max_expression_modes = 0;
  const MorphableModel model = LoadMorphableModel(model_path, mo);
  if (model.landmarks_ibug68.size() != 68) {
    ThrowError("The face model '", model_path, "' has no 68-landmark list; give another --model.");
  }
  impl_->yaw = std::make_unique<LandmarkYaw>(model);
  LandmarkDetectorOptions d;
  d.max_upsample = 0;  // faces in a walk-around fill a good part of the frame
  d.box_jitter = 0;
  d.mirror = false;
  impl_->detector = std::make_unique<LandmarkDetector>(d);
}

FaceYaw::~FaceYaw() = default;

bool FaceYaw::Estimate(const cv::Mat& bgr, double* yaw_deg) const {
  const std::vector<FaceDetection> faces = impl_->detector->Detect(bgr);
  if (faces.empty()) return false;
  return impl_->yaw->Estimate(faces[0].points, bgr.cols, bgr.rows, yaw_deg);
}

namespace {

// The least-squares line y = slope x + icept through the points added.
struct LineFit {
  double sx = 0, sy = 0, sxx = 0, sxy = 0, m = 0;
  void Add(double x, double y) { sx += x, sy += y, sxx += x * x, sxy += x * y, m += 1; }
  // False when the points fix no line (fewer than two, or all at one x).
  bool Solve(double* slope, double* icept) const {
    const double den = m * sxx - sx * sx;
    if (m < 2 || den <= 1e-9) return false;
    *slope = (m * sxy - sx * sy) / den;
    *icept = (sy - *slope * sx) / m;
    return true;
  }
};

// Which face detections (frames `face_at`, in order) calibrate the viewpoint. Landmarks read
// the yaw well near frontal; turned past ~45 degrees they snap to the face's outline and read
// 10-25 degrees short and erratic, and at the end of a run such a reading has the most
// leverage on the rate fitted there. So each run of detections (no gap above `gap_frames`) is
// accepted outwards from its near-frontal ones: a detection joins when it lies on the line,
// yaw against accumulated parallax, through the accepted ones within +- `window` frames on
// its inner side; the first that does not ends its side.
std::vector<char> YawsOnTheLine(const std::vector<int>& face_at,
                                const std::vector<double>& flow_sum,
                                const std::vector<FrameRecord>& frames, int gap_frames,
                                int window) {
  constexpr double kFrontalDeg = 20, kOffLineDeg = 6;  // degrees
  const auto yaw = [&](long q) { return frames[face_at[q]].yaw_deg; };
  std::vector<char> keep(face_at.size(), 1);
  for (size_t r0 = 0; r0 < face_at.size();) {
    size_t r1 = r0;  // [r0, r1]: one unbroken run
    while (r1 + 1 < face_at.size() && face_at[r1 + 1] - face_at[r1] <= gap_frames) ++r1;
    const long first = static_cast<long>(r0), last = static_cast<long>(r1);
    r0 = r1 + 1;
    // [lo, hi]: the near-frontal detections around the least turned one.
    long lo = first;
    for (long q = first; q <= last; ++q) {
      if (std::abs(yaw(q)) < std::abs(yaw(lo))) lo = q;
    }
    long hi = lo;
    while (lo > first && std::abs(yaw(lo - 1)) <= kFrontalDeg) --lo;
    while (hi < last && std::abs(yaw(hi + 1)) <= kFrontalDeg) ++hi;
    if (std::abs(yaw(lo)) > kFrontalDeg || hi == lo) continue;  // the run is kept as it is
    for (long q = first; q <= last; ++q) keep[q] = q >= lo && q <= hi;
    for (int dir : {-1, 1}) {
      for (long q = dir < 0 ? lo - 1 : hi + 1; q >= first && q <= last; q += dir) {
        LineFit line;
        for (long r = q - dir; std::abs(face_at[r] - face_at[q]) <= window; r -= dir) {
          line.Add(flow_sum[face_at[r]], yaw(r));
          if (r == (dir > 0 ? first : last)) break;
        }
        double slope = 0, icept = 0;
        if (!line.Solve(&slope, &icept) ||
            std::abs(yaw(q) - icept - slope * flow_sum[face_at[q]]) > kOffLineDeg) {
          break;
        }
        keep[q] = 1;
      }
    }
  }
  return keep;
}

double Sharpness(const cv::Mat& grey) {
  // At half the analysis size with a light pre-blur, so that sensor noise and compression
  // blocks, the same in smeared and sharp frames, do not count as detail. Motion blur smears
  // along one direction only: the sharpness is the weakest of eight directions' second
  // derivative energies.
  cv::Mat half, smooth, ixx, iyy, ixy;
  cv::resize(grey, half, cv::Size(), 0.5, 0.5, cv::INTER_AREA);
  cv::GaussianBlur(half, smooth, cv::Size(0, 0), 0.8);
  cv::Sobel(smooth, ixx, CV_32F, 2, 0);
  cv::Sobel(smooth, iyy, CV_32F, 0, 2);
  cv::Sobel(smooth, ixy, CV_32F, 1, 1);
  double weakest = 1e300;
  for (int k = 0; k < 8; ++k) {
    const double a = M_PI * k / 8, c = std::cos(a), s = std::sin(a);
    const cv::Mat d = c * c * ixx + 2 * c * s * ixy + s * s * iyy;
    weakest = std::min(weakest, cv::mean(d.mul(d))[0]);
  }
  return weakest;
}

// Parallax between two frames: corners tracked from `prev` to `next`, a homography fitted
// (what a turn of the camera alone, or a far background, would give), and the mean distance
// of the tracks from it. Shake and turning in place give none; walking around the subject
// moves the face against the room. False when too few corners track.
bool Parallax(const cv::Mat& prev, const cv::Mat& next, double* parallax) {
  std::vector<cv::Point2f> corners, moved;
  cv::goodFeaturesToTrack(prev, corners, 400, 0.01, 8);
  if (corners.size() < 12) return false;
  std::vector<uchar> status;
  std::vector<float> error;
  cv::calcOpticalFlowPyrLK(prev, next, corners, moved, status, error, cv::Size(21, 21), 3);
  std::vector<cv::Point2f> a, b;
  for (size_t i = 0; i < corners.size(); ++i) {
    if (status[i]) a.push_back(corners[i]), b.push_back(moved[i]);
  }
  if (a.size() < 12) return false;
  std::vector<uchar> inlier;
  const cv::Mat h = cv::findHomography(a, b, cv::RANSAC, 1.0, inlier);
  if (h.empty()) return false;
  std::vector<cv::Point2f> mapped;
  cv::perspectiveTransform(a, mapped, h);
  std::vector<double> residual(a.size()), noise;
  for (size_t i = 0; i < a.size(); ++i) {
    residual[i] = std::min(20.0, static_cast<double>(cv::norm(mapped[i] - b[i])));
    if (inlier[i]) noise.push_back(residual[i]);
  }
  // Only what lies beyond the tracking noise (the inliers' spread) is parallax: a camera
  // standing still gives none.
  const double floor = 3 * Median(noise);
  double sum = 0;
  for (double r : residual) sum += std::max(0.0, r - floor);
  *parallax = sum / a.size();
  return true;
}

// Medians of `values` over windows of +- `half` frames (a sorted sliding window would be
// faster; videos are short enough).
std::vector<double> WindowMedians(const std::vector<double>& values, int half) {
  std::vector<double> out(values.size());
  for (size_t i = 0; i < values.size(); ++i) {
    const size_t a = i > static_cast<size_t>(half) ? i - half : 0;
    const size_t b = std::min(values.size(), i + half + 1);
    out[i] = Median(std::vector<double>(values.begin() + a, values.begin() + b));
  }
  return out;
}

// Decodes on a thread of its own while `use` works on the frames in order: `prepare` (on the
// decoding thread) turns a frame into what `use` needs, or into an empty Mat to skip it.
// Returns the number of frames decoded.
int64_t ForEachFrame(VideoReader& reader,
                     const std::function<cv::Mat(int64_t, const cv::Mat&)>& prepare,
                     const std::function<void(int64_t, double, const cv::Mat&)>& use) {
  struct Item {
    int64_t index;
    double time;
    cv::Mat image;
  };
  std::deque<Item> queue;
  std::mutex mutex;
  std::condition_variable changed;
  bool done = false, stop = false;
  std::thread decoder([&] {
    cv::Mat frame;
    double t = 0;
    while (reader.Read(&frame, &t)) {
      Item item{reader.FramesRead() - 1, t, prepare(reader.FramesRead() - 1, frame)};
      std::unique_lock<std::mutex> lock(mutex);
      changed.wait(lock, [&] { return queue.size() < 8 || stop; });
      if (stop) break;
      if (!item.image.empty()) queue.push_back(std::move(item));
      changed.notify_all();
    }
    std::lock_guard<std::mutex> lock(mutex);
    done = true;
    changed.notify_all();
  });
  try {
    while (true) {
      Item item;
      {
        std::unique_lock<std::mutex> lock(mutex);
        changed.wait(lock, [&] { return !queue.empty() || done; });
        if (queue.empty()) break;
        item = std::move(queue.front());
        queue.pop_front();
        changed.notify_all();
      }
      use(item.index, item.time, item.image);
    }
  } catch (...) {
    {
      std::lock_guard<std::mutex> lock(mutex);
      stop = true;
      changed.notify_all();
    }
    decoder.join();
    throw;
  }
  decoder.join();
  return reader.FramesRead();
}

}  // namespace

nlohmann::json KeyframeSelection::ToJson() const {
  nlohmann::json j;
  j["video"] = {{"width", info.width},     {"height", info.height},
                {"fps", info.fps},         {"frames_in_container", info.frames},
                {"seconds", info.seconds}, {"rotation_deg", info.rotation_deg},
                {"codec", info.codec}};
  j["decoded_frames"] = frames.size();
  j["viewpoint_units"] = viewpoint_units;
  j["face_checks"] = face_checks;
  j["faces_found"] = faces_found;
  int blurred = 0;
  for (const FrameRecord& f : frames) blurred += f.blurred;
  j["blurred_frames"] = blurred;
  j["notes"] = notes;
  nlohmann::json kept = nlohmann::json::array();
  for (size_t k = 0; k < chosen.size(); ++k) {
    const FrameRecord& f = frames[chosen[k]];
    nlohmann::json e = {
        {"name", KeyframeName(f.index)},
        {"frame", f.index},
        {"time_s", f.time_s},
        {"sharpness", f.sharpness},
        {"sharpness_vs_neighbourhood", f.sharpness / std::max(1e-12, f.neighbourhood_median)},
        {"viewpoint", f.viewpoint},
        {"why", why[k]}};
    if (f.face) e["yaw_deg"] = f.yaw_deg;
    kept.push_back(e);
  }
  j["keyframes"] = kept;
  // Every frame, for the report's plot.
  nlohmann::json t = nlohmann::json::array(), s = nlohmann::json::array(),
                 b = nlohmann::json::array(), v = nlohmann::json::array();
  for (const FrameRecord& f : frames) {
    t.push_back(std::round(f.time_s * 1000) / 1000);
    s.push_back(f.sharpness / std::max(1e-12, f.window_median));
    b.push_back(f.blurred ? 1 : 0);
    v.push_back(f.viewpoint);
  }
  j["per_frame"] = {{"time_s", t}, {"relative_sharpness", s}, {"blurred", b}, {"viewpoint", v}};
  return j;
}

KeyframeSelection SelectKeyframes(const std::string& video_path, const KeyframeOptions& o,
                                  const FaceYaw* yaw) {
  o.Check();
  KeyframeSelection sel;
  VideoReader reader(video_path);
  sel.info = reader.Info();
  const double fps = sel.info.fps;
  const double scale = std::min(
      1.0, static_cast<double>(o.analysis_size) / std::max(sel.info.width, sel.info.height));
  const int face_every = o.face_every_s > 0 && yaw
                             ? std::max(1, static_cast<int>(std::lround(o.face_every_s * fps)))
                             : 0;

  // One pass: sharpness and flow per frame; the frames the face detector will see are kept.
  std::vector<cv::Mat> face_frames;
  std::vector<int> face_frame_of;
  std::vector<char> tracked;
  cv::Mat grey, prev;
  Progress progress("frames analysed", sel.info.frames > 0 ? sel.info.frames : 0);
  ForEachFrame(
      reader,
      [&](int64_t, const cv::Mat& frame) {
        cv::Mat small;
        cv::resize(frame, small, cv::Size(), scale, scale, cv::INTER_AREA);
        return small;
      },
      [&](int64_t index, double t, const cv::Mat& small) {
        FrameRecord r;
        r.index = index;
        r.time_s = t;
        cv::cvtColor(small, grey, cv::COLOR_BGR2GRAY);
        r.sharpness = Sharpness(grey);
        r.flow_px = 0;
        tracked.push_back(prev.empty() || Parallax(prev, grey, &r.flow_px));
        if (face_every && r.index % face_every == 0) {
          face_frames.push_back(small);
          face_frame_of.push_back(static_cast<int>(sel.frames.size()));
        }
        std::swap(prev, grey);
        sel.frames.push_back(r);
        progress.Tick();
      });
  progress.Finish();
  const int n = static_cast<int>(sel.frames.size());
  if (sel.info.frames > 0 && n < 0.9 * sel.info.frames) {
    LogWarning("frames: the video '", video_path, "' ended after ", n, " of ", sel.info.frames,
               " frames (truncated?); using the frames it has.");
  }
  if (n < o.min_frames) {
    ThrowError("The video '", video_path, "' has ", n, " frame", n == 1 ? "" : "s",
               "; a capture needs at least ", o.min_frames,
               " (film 10-30 s walking around the subject).");
  }
  // Steps where tracking failed (a smeared frame) take the previous step.
  for (int i = 1; i < n; ++i) {
    if (!tracked[i]) sel.frames[i].flow_px = sel.frames[i - 1].flow_px;
  }

  // Faces, in parallel (the detector is the costly part).
  sel.face_checks = static_cast<int>(face_frames.size());
  std::vector<int> found(face_frames.size(), 0);
  std::vector<double> yaws(face_frames.size(), 0);
#pragma omp parallel for schedule(dynamic)
  for (int k = 0; k < static_cast<int>(face_frames.size()); ++k) {
    found[k] = yaw->Estimate(face_frames[k], &yaws[k]);
  }
  for (size_t k = 0; k < face_frames.size(); ++k) {
    if (!found[k]) continue;
    FrameRecord& r = sel.frames[face_frame_of[k]];
    r.face = true;
    r.yaw_deg = yaws[k];
    ++sel.faces_found;
  }

  // Blur relative to the neighbouring frames.
  std::vector<double> sharp(n);
  for (int i = 0; i < n; ++i) sharp[i] = sel.frames[i].sharpness;
  const auto wide = WindowMedians(sharp, static_cast<int>(std::lround(o.blur_window_s * fps)));
  const auto near = WindowMedians(sharp, static_cast<int>(std::lround(o.neighbourhood_s * fps)));
  int blurred = 0;
  for (int i = 0; i < n; ++i) {
    FrameRecord& r = sel.frames[i];
    r.window_median = wide[i];
    r.neighbourhood_median = near[i];
    r.blurred = r.sharpness < o.blur_min_ratio * wide[i];
    blurred += r.blurred;
  }

  // The viewpoint: accumulated parallax, in degrees where the face's yaw calibrates it.
  std::vector<double> flow_sum(n, 0);
  for (int i = 1; i < n; ++i) flow_sum[i] = flow_sum[i - 1] + sel.frames[i].flow_px;
  // Degrees per pixel of parallax near each face detection: a line fitted to yaw against
  // accumulated parallax over the detections within +- 1 s (in one unbroken run of faces),
  // refitted without outliers. Parallax per degree changes along the walk (more or less of
  // the room in view), so the rate is local.
  std::vector<int> face_at;  // frames with a face, in order
  for (size_t k = 0; k < face_frame_of.size(); ++k) {
    if (found[k]) face_at.push_back(face_frame_of[k]);
  }
  const int gap_frames = 2 * std::max(1, face_every);
  const int window = std::max(1, static_cast<int>(std::lround(1.0 * fps)));
  std::vector<int64_t> dropped;
  {
    const std::vector<char> keep = YawsOnTheLine(face_at, flow_sum, sel.frames, gap_frames, window);
    std::vector<int> kept;
    for (size_t q = 0; q < face_at.size(); ++q) {
      if (keep[q]) {
        kept.push_back(face_at[q]);
      } else {
        dropped.push_back(sel.frames[face_at[q]].index);
      }
    }
    face_at = kept;
  }
  if (!dropped.empty()) {
    std::string list;
    for (int64_t f : dropped) list += StrCat(list.empty() ? "" : ", ", f);
    LogInfo("frames: the face's yaw at ", dropped.size(), " of ", dropped.size() + face_at.size(),
            " detections (frames ", list,
            ") is off the line of the less turned ones; not used to calibrate the viewpoint.");
  }
  std::vector<std::pair<int, double>> rates;  // frame, degrees per parallax px
  for (size_t q = 0; q < face_at.size(); ++q) {
    size_t a = q, b = q;
    while (a > 0 && face_at[a - 1] >= face_at[q] - window &&
           face_at[a] - face_at[a - 1] <= gap_frames)
      --a;
    while (b + 1 < face_at.size() && face_at[b + 1] <= face_at[q] + window &&
           face_at[b + 1] - face_at[b] <= gap_frames) {
      ++b;
    }
    std::vector<int> idx(face_at.begin() + a, face_at.begin() + b + 1);
    for (int pass = 0; pass < 2 && idx.size() >= 4; ++pass) {
      LineFit line;
      for (int i : idx) line.Add(flow_sum[i], sel.frames[i].yaw_deg);
      double slope = 0, icept = 0;
      if (!line.Solve(&slope, &icept)) break;
      if (pass == 1) {
        double lo = 1e300, hi = -1e300;
        for (int i : idx)
          lo = std::min(lo, sel.frames[i].yaw_deg), hi = std::max(hi, sel.frames[i].yaw_deg);
        if (hi - lo >= 2 && std::abs(slope) > 0) rates.emplace_back(face_at[q], std::abs(slope));
        break;
      }
      std::vector<double> res;
      for (int i : idx)
        res.push_back(std::abs(sel.frames[i].yaw_deg - icept - slope * flow_sum[i]));
      const double cut = 3 * std::max(0.5, Median(res));
      std::vector<int> kept;
      for (size_t r = 0; r < idx.size(); ++r) {
        if (res[r] <= cut) kept.push_back(idx[r]);
      }
      idx = kept;
    }
  }
  // A local rate departs at most 30 % from the median one (a detection at the edge of the
  // face's range is the least sure); between detections it is interpolated, beyond the first
  // and the last the median holds.
  double typical = 1;
  if (!rates.empty()) {
    std::vector<double> r;
    for (const auto& fr : rates) r.push_back(fr.second);
    typical = Median(r);
    for (auto& fr : rates) fr.second = std::clamp(fr.second, typical / 1.3, 1.3 * typical);
  }
  sel.viewpoint_units = rates.empty() ? "flow pixels" : "degrees";
  size_t next_rate = 0;
  for (int i = 1; i < n; ++i) {
    double c = 1;
    if (!rates.empty()) {
      while (next_rate < rates.size() && rates[next_rate].first < i) ++next_rate;
      if (next_rate == 0 || next_rate == rates.size()) {
        c = typical;
      } else {
        const auto& [f0, c0] = rates[next_rate - 1];
        const auto& [f1, c1] = rates[next_rate];
        c = c0 + (c1 - c0) * (i - f0) / std::max(1, f1 - f0);
      }
    }
    sel.frames[i].viewpoint = sel.frames[i - 1].viewpoint + c * sel.frames[i].flow_px;
  }

  std::vector<int> sharp_frames;
  for (int i = 0; i < n; ++i) {
    if (!sel.frames[i].blurred) sharp_frames.push_back(i);
  }
  if (static_cast<int>(sharp_frames.size()) < o.min_frames) {
    ThrowError("The video '", video_path, "' has ", sharp_frames.size(), " sharp frames of ", n,
               "; film again with steadier, slower movement.");
  }
  // Where the sharp frames lie along the walk, with stretches that have none (blur, a fast
  // swing) closed up, so that no keyframe is spent on them.
  const int want = std::min<int>(o.frames, static_cast<int>(sharp_frames.size()));
  const double range =
      sel.frames[sharp_frames.back()].viewpoint - sel.frames[sharp_frames.front()].viewpoint;
  if (!(range > 0)) {
    ThrowError(
        "The camera in '", video_path,
        "' does not move (no parallax between frames); walk around the subject while filming.");
  }
  const double cap = 0.3 * range / want;
  std::vector<double> place(n, 0);
  double along = 0;
  for (size_t q = 1; q < sharp_frames.size(); ++q) {
    const FrameRecord& a = sel.frames[sharp_frames[q - 1]];
    const FrameRecord& b = sel.frames[sharp_frames[q]];
    const double step = b.viewpoint - a.viewpoint;
    if (step > cap) {
      sel.notes.push_back(StrCat("No sharp frame between ", std::round(a.time_s * 100) / 100,
                                 " and ", std::round(b.time_s * 100) / 100, " s (",
                                 std::round(step * 10) / 10, " ", sel.viewpoint_units,
                                 " of the walk): no keyframe from there."));
    }
    along += std::min(step, cap);
    place[sharp_frames[q]] = along;
  }
  // N targets at the centres of N equal parts of the walk; each takes the frame sharpest
  // against its neighbourhood within the tolerance of its target.
  const double spacing = along / want;
  std::vector<char> taken(n, 0);
  for (int k = 0; k < want; ++k) {
    const double target = (k + 0.5) * spacing;
    int best = -1;
    int considered = 0;
    // The sharpest within the tolerance; when none there beats its neighbourhood, the
    // nearest one a little further that does.
    // (A frame off its target must be sharper to win: 0.2 more at the tolerance's edge.)
    double best_score = -1, best_rank = -1e300;
    for (int i : sharp_frames) {
      const double d = std::abs(place[i] - target) / spacing;
      if (taken[i] || d > o.position_tolerance) continue;
      ++considered;
      const double score =
          sel.frames[i].sharpness / std::max(1e-12, sel.frames[i].neighbourhood_median);
      const double rank = score - 0.8 * d;
      if (rank > best_rank) best_rank = rank, best_score = score, best = i;
    }
    if (best_score <= 1) {
      double nearest = 1e300;
      for (int i : sharp_frames) {
        const double d = std::abs(place[i] - target);
        if (taken[i] || d > 0.5 * spacing || d >= nearest) continue;
        if (sel.frames[i].sharpness > sel.frames[i].neighbourhood_median) nearest = d, best = i;
      }
    }
    if (best < 0) {
      sel.notes.push_back(StrCat("No frame for keyframe ", k + 1, " of ", want, "."));
      continue;
    }
    taken[best] = 1;
    sel.chosen.push_back(best);
    const FrameRecord& f = sel.frames[best];
    sel.why.push_back(StrCat(
        best_score > 1 ? StrCat("the sharpest of the ", considered, " frames at its place")
                       : std::string("the nearest frame sharper than its neighbours to its place"),
        " in the walk (viewpoint ", std::round(f.viewpoint * 10) / 10, " ", sel.viewpoint_units,
        "; ", std::round(100 * f.sharpness / std::max(1e-12, f.neighbourhood_median)) / 100,
        "x the median sharpness within ", o.neighbourhood_s, " s)"));
  }
  // In time order, with their reasons.
  std::vector<size_t> order(sel.chosen.size());
  for (size_t q = 0; q < order.size(); ++q) order[q] = q;
  std::sort(order.begin(), order.end(),
            [&](size_t a, size_t b) { return sel.chosen[a] < sel.chosen[b]; });
  std::vector<int> chosen;
  std::vector<std::string> why;
  for (size_t q : order) chosen.push_back(sel.chosen[q]), why.push_back(sel.why[q]);
  sel.chosen = chosen;
  sel.why = why;
  if (blurred > 0) {
    sel.notes.insert(sel.notes.begin(), StrCat(blurred, " of ", n, " frames are blurred (below ",
                                               o.blur_min_ratio, " of the median sharpness within ",
                                               o.blur_window_s, " s) and were not used."));
  }
  return sel;
}

FramesSummary RunFramesStage(const FramesStageOptions& o) {
  o.Check();
  const auto start = std::chrono::steady_clock::now();
  std::unique_ptr<FaceYaw> yaw;
  if (!o.model_path.empty()) yaw = std::make_unique<FaceYaw>(o.model_path);
  KeyframeSelection sel = SelectKeyframes(o.video_path, o.keyframes, yaw.get());
  if (yaw && o.require_face && sel.faces_found == 0) {
    ThrowError("No face was found in the ", sel.face_checks, " frames of '", o.video_path,
               "' that were checked; film the face, or pass --no-model to reconstruct the "
               "subject as an object.");
  }
  // The keyframes at full size, written beside the target folder, then moved in.
  const fs::path out = fs::absolute(o.out_dir).lexically_normal();
  const fs::path staging =
      out.parent_path() / (out.filename().string() + ".partial-" + std::to_string(getpid()));
  std::error_code ec;
  fs::remove_all(staging, ec);
  CreateDirs(staging.string());
  std::vector<int64_t> wanted;
  for (int i : sel.chosen) wanted.push_back(sel.frames[i].index);
  {
    VideoReader reader(o.video_path);
    const std::set<int64_t> wanted_set(wanted.begin(), wanted.end());
    size_t next = 0;
    Progress progress("keyframes written", wanted.size());
    ForEachFrame(
        reader,
        [&](int64_t index, const cv::Mat& frame) {
          return wanted_set.count(index) ? frame.clone() : cv::Mat();
        },
        [&](int64_t index, double, const cv::Mat& frame) {
          if (next >= wanted.size() || index != wanted[next]) return;
          std::vector<uchar> bytes;
          cv::imencode(".jpg", frame, bytes, {cv::IMWRITE_JPEG_QUALITY, o.jpeg_quality});
          WriteFileAtomic((staging / KeyframeName(index)).string(),
                          std::string(bytes.begin(), bytes.end()));
          ++next;
          progress.Tick();
        });
    progress.Finish();
    if (next < wanted.size()) {
      fs::remove_all(staging, ec);
      ThrowError("The video '", o.video_path, "' decoded differently the second time (frame ",
                 wanted[next], " missing); the file may be changing or damaged.");
    }
  }
  fs::remove_all(out, ec);
  fs::rename(staging, out, ec);
  if (ec) ThrowError("Cannot write the keyframes into '", out.string(), "': ", ec.message(), ".");
  nlohmann::json j = sel.ToJson();
  j["source"] = o.video_path;
  j["options"] = {{"frames", o.keyframes.frames},
                  {"analysis_size", o.keyframes.analysis_size},
                  {"blur_window_s", o.keyframes.blur_window_s},
                  {"blur_min_ratio", o.keyframes.blur_min_ratio},
                  {"neighbourhood_s", o.keyframes.neighbourhood_s},
                  {"position_tolerance", o.keyframes.position_tolerance},
                  {"face_every_s", o.keyframes.face_every_s}};
  FramesSummary s;
  s.decoded = static_cast<int>(sel.frames.size());
  for (const FrameRecord& f : sel.frames) s.blurred += f.blurred;
  s.chosen = static_cast<int>(sel.chosen.size());
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  j["seconds"] = s.seconds;
  WriteFileAtomic(o.frames_json, j.dump(1) + "\n");
  for (const std::string& note : sel.notes) LogInfo("frames: ", note);
  return s;
}

}  // namespace facemvs
