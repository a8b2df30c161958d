// synth --video: a walk-around video with its true camera per frame.
#include <chrono>
#include <cmath>
#include <filesystem>
#include <opencv2/imgproc.hpp>
#include <random>

#include "facemvs/core/camera_json.h"
#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/mesh_io.h"
#include "facemvs/core/progress.h"
#include "facemvs/synth/synth.h"
#include "facemvs/video/keyframes.h"
#include "facemvs/video/video_io.h"
#include "photo.h"

namespace facemvs {
namespace fs = std::filesystem;
using synth_internal::kDegToRad;

void VideoSynthOptions::Check() const {
  if (path.empty()) ThrowError("synth --video needs the MP4 file to write.");
  if (!(seconds >= 0.1 && seconds <= 600)) ThrowError("--video-seconds must be in [0.1, 600].");
  if (!(fps >= 1 && fps <= 120)) ThrowError("--fps must be in [1, 120].");
  if (!(shutter >= 0 && shutter <= 1)) ThrowError("--shutter must be in [0, 1] of a frame.");
  if (shake_deg < 0 || shaken_deg < 0) ThrowError("Shake amplitudes must not be negative.");
  if (!(shape_update_s > 0)) ThrowError("The shape update interval must be positive.");
  for (const auto* spans : {&shaken, &stops}) {
    for (const TimeSpan& s : *spans) {
      if (s.seconds <= 0 || s.start_s < 0 || s.start_s + s.seconds > seconds) {
        ThrowError("A stretch (", s.start_s, " s for ", s.seconds, " s) must lie inside the ",
                   seconds, " s video.");
      }
    }
  }
  VideoWriterOptions w;
  w.fps = fps;
  w.bitrate_mbps = bitrate_mbps;
  w.rotation_deg = rotation_deg;
  w.Check();
}

nlohmann::json VideoSynthOptions::ToJson() const {
  const auto spans = [](const std::vector<TimeSpan>& v) {
    nlohmann::json j = nlohmann::json::array();
    for (const TimeSpan& s : v) j.push_back({{"start_s", s.start_s}, {"seconds", s.seconds}});
    return j;
  };
  return {{"seconds", seconds},           {"fps", fps},
          {"shutter", shutter},           {"bitrate_mbps", bitrate_mbps},
          {"rotation_deg", rotation_deg}, {"shake_deg", shake_deg},
          {"shaken", spans(shaken)},      {"shaken_deg", shaken_deg},
          {"stops", spans(stops)},        {"shape_update_s", shape_update_s}};
}

namespace {

// Smooth noise: a sum of sinusoids with drawn phases, in [-1, 1].
struct Wobble {
  double f[3], phase[3];
  Wobble(std::mt19937& rng, double base_hz) {
    std::uniform_real_distribution<double> unit(0, 1);
    for (int k = 0; k < 3; ++k) {
      f[k] = base_hz * (1 + 0.7 * k) * (0.8 + 0.4 * unit(rng));
      phase[k] = 2 * M_PI * unit(rng);
    }
  }
  double operator()(double t) const {
    double v = 0;
    for (int k = 0; k < 3; ++k) v += std::sin(2 * M_PI * f[k] * t + phase[k]) / (k + 1);
    return v / 1.8333;
  }
};

// Where the camera is at time t.
class CameraPath {
 public:
  CameraPath(const SynthOptions& o, const VideoSynthOptions& v, const Eigen::Vector3d& center)
      : o_(o), v_(v), center_(center) {
    std::mt19937 rng(o.seed * 31337u + 17u);
    for (int a = 0; a < 3; ++a) shake_.emplace_back(rng, 1.1);
    elevation_ = std::make_unique<Wobble>(rng, 0.09);
    distance_ = std::make_unique<Wobble>(rng, 0.15);
    // Progress along the arc: steady walking, slowing into and out of each stop.
    const int steps = static_cast<int>(std::ceil(v.seconds * 400)) + 1;
    progress_.assign(steps + 1, 0);
    for (int i = 1; i <= steps; ++i) {
      const double t = (i - 0.5) / 400.0;
      progress_[i] = progress_[i - 1] + Speed(t);
    }
    for (double& p : progress_) p /= std::max(1e-9, progress_.back());
  }

  double Progress(double t) const {
    const double x = std::clamp(t * 400.0, 0.0, static_cast<double>(progress_.size() - 1));
    const size_t i = std::min(static_cast<size_t>(x), progress_.size() - 2);
    return progress_[i] + (x - i) * (progress_[i + 1] - progress_[i]);
  }
  double AzimuthDeg(double t) const { return -0.5 * o_.arc_deg + o_.arc_deg * Progress(t); }
  double ElevationDeg(double t) const { return o_.elevation_jitter_deg * (*elevation_)(t); }
  bool Shaken(double t) const {
    for (const TimeSpan& s : v_.shaken)
      if (s.Contains(t)) return true;
    return false;
  }
  bool Stopped(double t) const {
    for (const TimeSpan& s : v_.stops)
      if (s.Contains(t)) return true;
    return false;
  }

  Rigid3d CamFromWorld(double t) const {
    const double az = AzimuthDeg(t) * kDegToRad, el = ElevationDeg(t) * kDegToRad;
    const double d = o_.distance * (1 + 0.03 * (*distance_)(t));
    const Eigen::Vector3d eye =
        center_ +
        d * Eigen::Vector3d(std::sin(az) * std::cos(el), std::sin(el), std::cos(az) * std::cos(el));
    Rigid3d pose = LookAt(eye, center_, Eigen::Vector3d::UnitY());
    // The hand: a small shake always, a hard one in the shaken stretches (ramped in and out
    // over 0.05 s).
    double hard = 0;
    for (const TimeSpan& s : v_.shaken) {
      const double in = std::clamp((t - s.start_s + 0.05) / 0.05, 0.0, 1.0);
      const double out = std::clamp((s.start_s + s.seconds - t) / 0.05, 0.0, 1.0);
      hard = std::max(hard, std::min(in, out));
    }
    // The hard shake traces circles (a hand swinging the phone): its speed never drops to
    // zero, so every frame of the stretch is smeared.
    const double phase = 2 * M_PI * 4.0 * t;
    Eigen::Vector3d w(std::sin(phase), std::cos(phase), 0);
    w *= hard * v_.shaken_deg;
    for (int a = 0; a < 3; ++a) w[a] += v_.shake_deg * shake_[a](t);
    w *= kDegToRad;
    w.z() *= 0.5;  // less roll than pan and tilt
    Rigid3d shake;
    shake.rotation = Eigen::Quaterniond(
        Eigen::AngleAxisd(w.norm(), w.norm() > 0 ? w.normalized() : Eigen::Vector3d::UnitX()));
    return shake * pose;
  }

 private:
  double Speed(double t) const {
    double speed = 1;
    for (const TimeSpan& s : v_.stops) {
      // 0 inside, easing over 0.3 s on either side.
      const double before = (s.start_s - t) / 0.3, after = (t - s.start_s - s.seconds) / 0.3;
      const double x = std::max(before, after);
      if (x <= 0) return 0;
      if (x < 1) speed = std::min(speed, 0.5 - 0.5 * std::cos(M_PI * x));
    }
    return speed;
  }

  const SynthOptions& o_;
  const VideoSynthOptions& v_;
  Eigen::Vector3d center_;
  std::vector<Wobble> shake_;
  std::unique_ptr<Wobble> elevation_, distance_;
  std::vector<double> progress_;
};

// Motion blur from the camera's motion over the exposure: each pixel averages the frame
// along the path its scene point takes between shutter open and close (the scene is still
// within the exposure; occlusion changes inside it are ignored). Returns the median path
// length in pixels.
double BlurByMotion(const Camera& camera, const Rigid3d& mid, const Rigid3d& open,
                    const Rigid3d& close, const cv::Mat& depth, const Eigen::Vector3d& center,
                    cv::Mat* image) {
  const cv::Mat src = image->clone();
  const Rigid3d world_from_mid = mid.Inverse();
  const Eigen::Vector3d eye = world_from_mid.translation;
  std::vector<float> lengths(static_cast<size_t>(camera.height));
#pragma omp parallel for schedule(dynamic, 8)
  for (int y = 0; y < camera.height; ++y) {
    cv::Vec3f* out = image->ptr<cv::Vec3f>(y);
    std::vector<float> row_lengths;
    for (int x = 0; x < camera.width; ++x) {
      const Eigen::Vector2d q(x + 0.5, y + 0.5);
      const Eigen::Vector2d n = camera.CamFromImg(q);
      const Eigen::Vector3d ray(n.x(), n.y(), 1);
      const float z = depth.at<float>(y, x);
      const Eigen::Vector3d world =
          z > 0 ? world_from_mid * (z * ray)
                : synth_internal::BackgroundPoint(eye, world_from_mid.rotation * ray, center);
      const Eigen::Vector3d a = open * world, b = close * world;
      if (a.z() <= 0 || b.z() <= 0) continue;
      // The pixel sees, at time tau, what the mid frame shows at q - (p_tau - q).
      const Eigen::Vector2d from = 2 * q - camera.Project(a), to = 2 * q - camera.Project(b);
      const double length = (to - from).norm();
      if (x % 16 == 0) row_lengths.push_back(static_cast<float>(length));
      if (length < 0.3) continue;
      const int taps = std::min(64, static_cast<int>(std::ceil(length)) + 1);
      cv::Vec3f sum(0, 0, 0);
      for (int k = 0; k < taps; ++k) {
        const Eigen::Vector2d p =
            from + (to - from) * ((k + 0.5) / taps) - Eigen::Vector2d(0.5, 0.5);
        const float px = static_cast<float>(std::clamp(p.x(), 0.0, camera.width - 1.001));
        const float py = static_cast<float>(std::clamp(p.y(), 0.0, camera.height - 1.001));
        const int x0 = static_cast<int>(px), y0 = static_cast<int>(py);
        const float fx = px - x0, fy = py - y0;
        const cv::Vec3f* r0 = src.ptr<cv::Vec3f>(y0);
        const cv::Vec3f* r1 = src.ptr<cv::Vec3f>(y0 + 1);
        sum += (1 - fy) * ((1 - fx) * r0[x0] + fx * r0[x0 + 1]) +
               fy * ((1 - fx) * r1[x0] + fx * r1[x0 + 1]);
      }
      out[x] = sum * (1.0f / taps);
    }
    std::nth_element(row_lengths.begin(), row_lengths.begin() + row_lengths.size() / 2,
                     row_lengths.end());
    lengths[y] = row_lengths.empty() ? 0 : row_lengths[row_lengths.size() / 2];
  }
  std::nth_element(lengths.begin(), lengths.begin() + lengths.size() / 2, lengths.end());
  return lengths[lengths.size() / 2];
}

}  // namespace

SynthSummary RunSynthVideo(const SynthOptions& o, const VideoSynthOptions& v,
                           const SynthSubject& subject) {
  o.Check();
  v.Check();
  const auto start = std::chrono::steady_clock::now();
  if (o.k1 != 0 || o.k2 != 0) ThrowError("synth --video renders a pinhole lens; drop --k1 / --k2.");
  synth_internal::StagingDir out(o.out_dir);
  for (const char* dir : {"sparse", "truth"}) CreateDirs(out.Path(dir));
  // A video inside --out is written into the staging folder with the rest.
  std::string video_path = v.path;
  {
    const fs::path target = fs::absolute(v.path).lexically_normal();
    const fs::path base = fs::absolute(o.out_dir).lexically_normal();
    const fs::path rel = target.lexically_relative(base);
    if (!rel.empty() && *rel.begin() != "..") {
      video_path = out.Path(rel.string());
      CreateDirs(ParentPath(video_path));
    } else if (!ParentPath(target.string()).empty()) {
      CreateDirs(ParentPath(target.string()));
    }
  }

  const Camera camera = synth_internal::MakeCamera(o);
  const CameraPath path(o, v, subject.head_center);
  const PhotoRealism& realism = o.realism;
  const bool shaded = realism.specular > 0 || realism.subsurface > 0 || realism.environment;
  const bool varied = realism.expression_jitter > 0 && !subject.shape_changes.empty();
  RenderOptions surface_options = o.lighting;
  surface_options.surface_buffers = shaded;

  // Slow drifts of auto exposure, white balance, focus, breathing and the subject's sway.
  std::mt19937 rng(o.seed * 7919u + 5u);
  const Wobble exposure(rng, 0.1), focus(rng, 0.2);
  std::vector<Wobble> balance, sway, shapes;
  for (int c = 0; c < 3; ++c) balance.emplace_back(rng, 0.07);
  for (int c = 0; c < 6; ++c) sway.emplace_back(rng, 0.2);
  for (size_t k = 0; k < subject.shape_changes.size(); ++k) shapes.emplace_back(rng, 0.25);
  const double metres_per_px = o.distance / camera.CalibrationMatrix()(0, 0);

  VideoWriterOptions wo;
  wo.fps = v.fps;
  wo.bitrate_mbps = v.bitrate_mbps;
  wo.rotation_deg = v.rotation_deg;
  VideoWriter writer(video_path, camera.width, camera.height, wo);

  SparseModel model;
  model.cameras[camera.camera_id] = camera;
  nlohmann::json frames = nlohmann::json::array();
  const int count = std::max(1, static_cast<int>(std::floor(v.seconds * v.fps)));
  std::unique_ptr<Renderer> renderer;
  std::unique_ptr<RayCaster> caster;
  int shape_epoch = -1;
  std::vector<double> weights;
  Progress progress("synth video frames", count);
  for (int i = 0; i < count; ++i) {
    const double t = i / v.fps;
    // The mesh changes with breathing and expression every shape_update_s.
    const int epoch = varied ? static_cast<int>(t / v.shape_update_s) : 0;
    if (epoch != shape_epoch) {
      shape_epoch = epoch;
      TriangleMesh mesh = subject.mesh;
      weights.clear();
      if (varied) {
        const double ts = epoch * v.shape_update_s;
        for (size_t k = 0; k < subject.shape_changes.size(); ++k) {
          weights.push_back(realism.expression_jitter * 0.5 * (1 + shapes[k](ts)));
          for (size_t p = 0; p < mesh.vertices.size(); ++p) {
            mesh.vertices[p] += static_cast<float>(weights.back()) * subject.shape_changes[k][p];
          }
        }
        mesh.normals.clear();
        mesh.ComputeVertexNormals();
      }
      renderer = CreateRenderer(RendererType::kEmbree, mesh, surface_options);
      caster = shaded && realism.environment ? std::make_unique<RayCaster>(mesh) : nullptr;
    }
    // The subject sways about its head centre (a few pixels).
    Rigid3d world_from_subject;
    if (realism.motion_px > 0) {
      const double amount = realism.motion_px * metres_per_px;
      const Eigen::Vector3d shift(sway[0](t), sway[1](t), sway[2](t));
      const Eigen::Vector3d turn(sway[3](t), sway[4](t), sway[5](t));
      world_from_subject.rotation = Eigen::Quaterniond(
          Eigen::AngleAxisd(0.5 * amount / 0.1 * turn.norm(),
                            turn.norm() > 0 ? turn.normalized() : Eigen::Vector3d::UnitY()));
      world_from_subject.translation =
          subject.head_center - world_from_subject.rotation * subject.head_center + amount * shift;
    }
    const Rigid3d cam_from_world = path.CamFromWorld(t);
    const Rigid3d cam_from_subject = cam_from_world * world_from_subject;
    // As the photos: the depth at the pixel centres (for the motion blur), the colour from
    // supersample x supersample samples over each pixel's area, as a sensor integrates it.
    const RenderResult r = renderer->Render(camera, cam_from_subject);
    const int ss = o.supersample;
    const Camera fine =
        ss == 1 ? camera : ResizeCamera(camera, ss * camera.width, ss * camera.height);
    const RenderResult fine_render = ss == 1 ? r : renderer->Render(fine, cam_from_subject);
    cv::Mat color = shaded ? synth_internal::ShadePhoto(o, fine_render, fine, cam_from_subject,
                                                        caster.get())
                           : fine_render.color.clone();
    synth_internal::FillBackground(o, fine, cam_from_world, fine_render.mask, subject.head_center,
                                   &color);
    if (ss > 1) cv::resize(color, color, {camera.width, camera.height}, 0, 0, cv::INTER_AREA);
    const double half = 0.5 * v.shutter / v.fps;
    const double blur_px =
        v.shutter > 0
            ? BlurByMotion(camera, cam_from_world, path.CamFromWorld(t - half),
                           path.CamFromWorld(t + half), r.depth, subject.head_center, &color)
            : 0;
    // Auto exposure and white balance drift; focus breathes; the sensor adds noise.
    SynthOptions develop = o;
    develop.exposure_jitter = 0;
    develop.realism.white_balance_jitter = 0;
    develop.realism.defocus_max_px = 0;
    develop.realism.jpeg_quality_min = develop.realism.jpeg_quality_max = 0;
    if (realism.defocus_max_px > 0) {
      develop.blur_sigma = 0.25 + (realism.defocus_max_px - 0.25) * 0.5 * (1 + focus(t));
    }
    std::vector<cv::Mat> channels;
    cv::split(color, channels);
    double gains[3];
    for (int c = 0; c < 3; ++c) {
      gains[c] = (1 + o.exposure_jitter * exposure(t)) *
                 (1 + realism.white_balance_jitter * balance[c](t));
      channels[c] *= gains[c];
    }
    cv::merge(channels, color);
    std::mt19937 frame_rng(o.seed * 104729u + static_cast<uint32_t>(i));
    synth_internal::DevelopedPhoto developed;
    writer.Write(synth_internal::DevelopImage(develop, color, frame_rng, &developed));

    Image image;
    image.image_id = i + 1;
    image.camera_id = camera.camera_id;
    image.name = KeyframeName(i);
    image.cam_from_world = cam_from_world;
    model.images[image.image_id] = image;
    frames.push_back({{"frame", i},
                      {"name", image.name},
                      {"time_s", t},
                      {"azimuth_deg", path.AzimuthDeg(t)},
                      {"elevation_deg", path.ElevationDeg(t)},
                      {"shaken", path.Shaken(t)},
                      {"stopped", path.Stopped(t)},
                      {"motion_blur_px", blur_px},
                      {"defocus_px", develop.blur_sigma},
                      {"gain_bgr", {gains[0], gains[1], gains[2]}},
                      {"shape_weights", weights}});
    progress.Tick();
  }
  progress.Finish();
  writer.Close();
  WriteSparseModelText(model, out.Path("sparse"));
  TriangleMesh truth_mesh = subject.mesh;
  if (truth_mesh.HasTexture() && truth_mesh.texture_name.empty())
    truth_mesh.texture_name = "mesh.png";
  WriteObjFile(truth_mesh, out.Path("truth/mesh.obj"));
  nlohmann::json truth = synth_internal::TruthJson(o, camera, subject);
  truth["video"] = v.ToJson();
  truth["video_file"] = fs::absolute(v.path).lexically_normal().string();
  truth["cameras"] = "../sparse (every frame, named frame_NNNNNN.jpg by its index)";
  truth["frames"] = frames;
  WriteFileAtomic(out.Path("truth/truth.json"), truth.dump(1) + "\n");
  out.Commit();
  SynthSummary summary;
  summary.views = count;
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return summary;
}

}  // namespace facemvs
