#include "facemvs/synth/synth.h"

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <opencv2/imgproc.hpp>
#include <random>

#include "facemvs/core/camera_json.h"
#include "facemvs/core/dense_io.h"
#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/logging.h"
#include "facemvs/core/mesh_io.h"
#include "facemvs/core/progress.h"
#include "facemvs/synth/procedural_head.h"
#include "noise.h"
#include "photo.h"

namespace facemvs {
namespace fs = std::filesystem;
namespace synth_internal {

Camera MakeCamera(const SynthOptions& o) {
  Intrinsics k;
  k.fx = k.fy = 0.5 * o.width / std::tan(0.5 * o.hfov_deg * kDegToRad);
  k.cx = 0.5 * o.width;
  k.cy = 0.5 * o.height;
  k.k1 = o.k1;
  k.k2 = o.k2;
  const bool distorted = o.k1 != 0 || o.k2 != 0;
  Camera camera =
      Camera::Create(distorted ? CameraModel::kOpenCV : CameraModel::kPinhole, o.width, o.height, k);
  camera.camera_id = 1;
  return camera;
}

Eigen::Vector3d BackgroundPoint(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir,
                                const Eigen::Vector3d& center) {
  const double radius = kBackgroundRadius;
  const Eigen::Vector3d oc = origin - center;
  const double b = oc.dot(dir), c = oc.squaredNorm() - radius * radius, a = dir.squaredNorm();
  const double t = (-b + std::sqrt(std::max(0.0, b * b - a * c))) / a;
  return origin + t * dir;
}

Eigen::Vector3f BackgroundColor(const SynthOptions& o, const Eigen::Vector3d& origin,
                                const Eigen::Vector3d& dir, const Eigen::Vector3d& center) {
  if (o.background == SynthBackground::kPlain) {
    const float shade = static_cast<float>(0.05 * dir.normalized().y());
    return Eigen::Vector3f(0.60f, 0.62f, 0.64f) + Eigen::Vector3f::Constant(shade);
  }
  const Eigen::Vector3f p = BackgroundPoint(origin, dir, center).cast<float>();
  using synth_internal::Fbm;
  const float n1 = Fbm(p, 2.0f, 4, o.seed + 1000u), n2 = Fbm(p, 8.0f, 4, o.seed + 2000u);
  const float n3 = Fbm(p, 40.0f, 2, o.seed + 3000u);
  Eigen::Vector3f color(0.3f + 0.6f * n1, 0.25f + 0.5f * n2, 0.2f + 0.6f * (1 - n1));
  // Blocky objects (shelves, posters): piecewise-constant cells.
  const Eigen::Vector3f cell = (p * 3.0f).array().floor();
  const float block = synth_internal::Lattice(static_cast<int>(cell.x()), static_cast<int>(cell.y()),
                                              static_cast<int>(cell.z()), o.seed + 4000u);
  if (block > 0.6f) color = color * 0.5f + Eigen::Vector3f(block, 1 - block, 0.5f) * 0.5f;
  return (color * (0.8f + 0.4f * n3)).cwiseMin(1.0f);
}

void FillBackground(const SynthOptions& o, const Camera& camera, const Rigid3d& cam_from_world,
                    const cv::Mat& mask, const Eigen::Vector3d& head_center, cv::Mat* color) {
  const Eigen::Matrix3d world_from_cam = cam_from_world.rotation.inverse().toRotationMatrix();
  const Eigen::Vector3d eye = cam_from_world.Inverse().translation;
#pragma omp parallel for schedule(dynamic, 8)
  for (int y = 0; y < camera.height; ++y) {
    for (int x = 0; x < camera.width; ++x) {
      if (mask.at<uint8_t>(y, x)) continue;
      const Eigen::Vector2d n = camera.CamFromImg({x + 0.5, y + 0.5});
      const Eigen::Vector3f rgb =
          BackgroundColor(o, eye, world_from_cam * Eigen::Vector3d(n.x(), n.y(), 1), head_center);
      color->at<cv::Vec3f>(y, x) = cv::Vec3f(rgb.z(), rgb.y(), rgb.x());
    }
  }
}

nlohmann::json TruthJson(const SynthOptions& o, const Camera& camera, const SynthSubject& subject) {
  const Intrinsics k = camera.GetIntrinsics();
  return {
      {"units", "metres"},
      {"subject", subject.description},
      {"up", {0, 1, 0}},
      {"forward", {0, 0, 1}},
      {"head_center", {subject.head_center.x(), subject.head_center.y(), subject.head_center.z()}},
      {"camera",
       {{"model", CameraModelName(camera.model)},
        {"width", camera.width},
        {"height", camera.height},
        {"fx", k.fx},
        {"fy", k.fy},
        {"cx", k.cx},
        {"cy", k.cy},
        {"k1", k.k1},
        {"k2", k.k2}}},
      {"options", o.ToJson()},
      {"mesh", "mesh.obj"},
      {"subject_truth", subject.truth}};
}

}  // namespace synth_internal

namespace {

using synth_internal::BackgroundColor;
using synth_internal::kDegToRad;
using synth_internal::MakeCamera;
using synth_internal::StagingDir;

std::string ViewName(int i, const SynthOptions& o) {
  char name[32];
  std::snprintf(name, sizeof(name), "view_%03d%s", i,
                o.realism.jpeg_quality_min > 0 ? ".jpg" : ".png");
  return name;
}

struct BoardShot {
  Rigid3d cam_from_board;
  cv::Mat image;
};

// A chessboard photo: board plane z = 0 in board coordinates, squares of `square` metres,
// 1-square white margin; rendered with 3x3 supersampling through the full lens model.
BoardShot RenderBoard(const SynthOptions& o, const Camera& camera, std::mt19937& rng) {
  const int squares_x = o.board_columns + 1, squares_y = o.board_rows + 1;
  const double s = o.board_square;
  const double w = squares_x * s, h = squares_y * s;
  std::uniform_real_distribution<double> uni(-1, 1);
  BoardShot shot;
  for (int attempt = 0; attempt < 1000; ++attempt) {
    // Boards near the camera and spread over the whole frame, corners included, so that
    // the distortion is constrained where it is strongest.
    const double distance = 0.35 + 0.3 * (uni(rng) + 1) / 2;
    const Eigen::Vector3d axis = Eigen::Vector3d(uni(rng), uni(rng), 0.3 * uni(rng)).normalized();
    const double tilt = (10 + 30 * (uni(rng) + 1) / 2) * kDegToRad;
    const Eigen::Quaterniond rotation =
        Eigen::Quaterniond(Eigen::AngleAxisd(tilt, axis)) *
        Eigen::Quaterniond(Eigen::AngleAxisd(0.25 * uni(rng), Eigen::Vector3d::UnitZ()));
    const Eigen::Vector2d target(camera.width * (0.5 + 0.42 * uni(rng)),
                                 camera.height * (0.5 + 0.42 * uni(rng)));
    const Eigen::Vector2d ray = camera.CamFromImg(target);
    const Eigen::Vector3d center = distance * Eigen::Vector3d(ray.x(), ray.y(), 1.0);
    shot.cam_from_board.rotation = rotation;
    shot.cam_from_board.translation = center - rotation * Eigen::Vector3d(w / 2, h / 2, 0);
    bool inside = true;
    for (double bx : {-0.5 * s, w + 0.5 * s}) {
      for (double by : {-0.5 * s, h + 0.5 * s}) {
        const Eigen::Vector3d pc = shot.cam_from_board * Eigen::Vector3d(bx, by, 0);
        const Eigen::Vector2d px = camera.Project(pc);
        inside &= pc.z() > 0.1 && px.x() > 10 && px.y() > 10 && px.x() < camera.width - 10 &&
                  px.y() < camera.height - 10;
      }
    }
    if (inside) break;
  }
  const Rigid3d board_from_cam = shot.cam_from_board.Inverse();
  const Eigen::Matrix3d r = board_from_cam.rotation.toRotationMatrix();
  const Eigen::Vector3d origin = board_from_cam.translation;
  cv::Mat image(camera.height, camera.width, CV_32FC3);
  const float gain = static_cast<float>(0.85 + 0.1 * uni(rng));
  cv::parallel_for_(cv::Range(0, camera.height), [&](const cv::Range& range) {
    for (int y = range.start; y < range.end; ++y) {
      for (int x = 0; x < camera.width; ++x) {
        float sum = 0;
        for (int sy = 0; sy < 3; ++sy) {
          for (int sx = 0; sx < 3; ++sx) {
            const Eigen::Vector2d n = camera.CamFromImg({x + (sx + 0.5) / 3, y + (sy + 0.5) / 3});
            const Eigen::Vector3d dir = r * Eigen::Vector3d(n.x(), n.y(), 1);
            float value = 0.35f;  // the room behind the board
            if (dir.z() * origin.z() < 0) {
              const double t = -origin.z() / dir.z();
              const double bx = origin.x() + t * dir.x(), by = origin.y() + t * dir.y();
              if (bx > -s && by > -s && bx < w + s && by < h + s) {
                value = 0.92f;
                if (bx >= 0 && by >= 0 && bx < w && by < h) {
                  const int ix = static_cast<int>(bx / s), iy = static_cast<int>(by / s);
                  if ((ix + iy) % 2 == 0) value = 0.08f;
                }
              } else {
                value = 0.3f + 0.2f * synth_internal::ValueNoise(
                                          Eigen::Vector3f(static_cast<float>(x) / 40,
                                                          static_cast<float>(y) / 40, 0),
                                          o.seed);
              }
            }
            sum += value;
          }
        }
        const float v = gain * sum / 9;
        image.at<cv::Vec3f>(y, x) = cv::Vec3f(v, v, v);
      }
    }
  });
  shot.image = image;
  return shot;
}

nlohmann::json PoseJson(const Rigid3d& t) {
  const auto& q = t.rotation;
  return {{"qw", q.w()}, {"qx", q.x()}, {"qy", q.y()}, {"qz", q.z()},
          {"tx", t.translation.x()}, {"ty", t.translation.y()}, {"tz", t.translation.z()}};
}

}  // namespace

void SynthOptions::Check() const {
  if (out_dir.empty()) ThrowError("synth needs an output folder (--out).");
  if (views < 1 || views > 1000) ThrowError("--views must be 1 to 1000 (got ", views, ").");
  if (width < 16 || height < 16 || width > 16384 || height > 16384) {
    ThrowError("--size must be between 16x16 and 16384x16384 (got ", width, "x", height, ").");
  }
  if (!(arc_deg >= 0 && arc_deg <= 360)) ThrowError("--arc must be 0 to 360 degrees.");
  if (!(hfov_deg > 1 && hfov_deg < 170)) ThrowError("--hfov must be between 1 and 170 degrees.");
  if (!(distance > 0.05)) ThrowError("--distance must be above 0.05 m.");
  if (!(elevation_jitter_deg >= 0 && elevation_jitter_deg < 80)) {
    ThrowError("--elevation-jitter must be 0 to 80 degrees.");
  }
  if (!(noise_sigma >= 0 && noise_sigma < 1) || !(exposure_jitter >= 0 && exposure_jitter < 1) ||
      !(blur_sigma >= 0 && blur_sigma < 50)) {
    ThrowError("--noise and --exposure-jitter must be in [0, 1), --blur in [0, 50).");
  }
  if (supersample < 1 || supersample > 4) ThrowError("--supersample must be 1 to 4.");
  if (calibration_views < 0 || calibration_views > 100) {
    ThrowError("--calibration-views must be 0 to 100.");
  }
  if (board_columns < 2 || board_rows < 2 || !(board_square > 0)) {
    ThrowError("The chessboard needs at least 2x2 inner corners and a positive square size.");
  }
  if (!rig_cameras.empty() && !DirExists(rig_cameras)) {
    ThrowError("synth: the rig '", rig_cameras, "' is not a COLMAP model folder.");
  }
  lighting.Check();
  realism.Check();
  MakeCamera(*this).Check();
}

nlohmann::json SynthOptions::ToJson() const {
  return {{"views", views},
          {"rig_cameras", rig_cameras},
          {"arc_deg", arc_deg},
          {"elevation_jitter_deg", elevation_jitter_deg},
          {"distance_m", distance},
          {"width", width},
          {"height", height},
          {"hfov_deg", hfov_deg},
          {"k1", k1},
          {"k2", k2},
          {"noise_sigma", noise_sigma},
          {"exposure_jitter", exposure_jitter},
          {"blur_sigma", blur_sigma},
          {"supersample", supersample},
          {"background", background == SynthBackground::kPlain ? "plain" : "clutter"},
          {"seed", seed},
          {"calibration_views", calibration_views},
          {"realism", realism.ToJson()},
          {"board", {{"inner_corners", {board_columns, board_rows}}, {"square_m", board_square}}},
          {"lighting",
           {{"ambient", lighting.ambient},
            {"diffuse", lighting.diffuse},
            {"light_direction_in_world",
             {lighting.light_direction_in_world.x(), lighting.light_direction_in_world.y(),
              lighting.light_direction_in_world.z()}}}}};
}

bool PhotoRealism::Any() const {
  return specular > 0 || subsurface > 0 || environment || white_balance_jitter > 0 ||
         vignetting > 0 || defocus_max_px > 0 || shot_noise > 0 || jpeg_quality_min > 0 ||
         motion_px > 0 || expression_jitter > 0 || exif_focal;
}

void PhotoRealism::Check() const {
  if (!(specular >= 0 && specular <= 5) || !(roughness > 0 && roughness <= 1) ||
      !(roughness_variation >= 0 && roughness_variation < 1)) {
    ThrowError("--specular must be 0 to 5, --roughness in (0, 1], its variation in [0, 1).");
  }
  if (!(subsurface >= 0 && subsurface <= 2) || !(white_balance_jitter >= 0 && white_balance_jitter < 1) ||
      !(vignetting >= 0 && vignetting < 1)) {
    ThrowError("--subsurface must be 0 to 2, --white-balance-jitter and --vignetting in [0, 1).");
  }
  if (!(defocus_max_px >= 0 && defocus_max_px < 50) || !(shot_noise >= 0 && shot_noise < 1)) {
    ThrowError("--defocus must be 0 to 50 px and --shot-noise in [0, 1).");
  }
  if (jpeg_quality_min != 0 || jpeg_quality_max != 0) {
    if (jpeg_quality_min < 1 || jpeg_quality_max > 100 || jpeg_quality_min > jpeg_quality_max) {
      ThrowError("--jpeg must be a quality range MIN-MAX within 1-100 (got ", jpeg_quality_min,
                 "-", jpeg_quality_max, ").");
    }
  }
  if (!(motion_px >= 0 && motion_px < 100) || !(expression_jitter >= 0 && expression_jitter <= 1)) {
    ThrowError("--motion must be 0 to 100 px and --expression-jitter 0 to 1.");
  }
}

nlohmann::json PhotoRealism::ToJson() const {
  return {{"specular", specular},
          {"roughness", roughness},
          {"roughness_variation", roughness_variation},
          {"subsurface", subsurface},
          {"environment", environment},
          {"white_balance_jitter", white_balance_jitter},
          {"vignetting", vignetting},
          {"defocus_max_px", defocus_max_px},
          {"shot_noise", shot_noise},
          {"jpeg_quality", {jpeg_quality_min, jpeg_quality_max}},
          {"motion_px", motion_px},
          {"expression_jitter", expression_jitter},
          {"exif_focal", exif_focal}};
}

void SynthOptions::MakeRealistic() {
  // A phone in a lit room: skin's sheen and soft shading, mixed light, auto exposure and
  // white balance that drift from shot to shot, a lens that vignettes and focuses a little
  // differently each time, sensor noise, JPEG, a subject who breathes, blinks and sways.
  realism.specular = 0.3;
  realism.subsurface = 0.4;
  realism.environment = true;
  realism.white_balance_jitter = 0.04;
  realism.vignetting = 0.3;
  realism.defocus_max_px = 1.0;
  realism.shot_noise = 0.0004;
  realism.jpeg_quality_min = 85;
  realism.jpeg_quality_max = 92;
  realism.motion_px = 2;
  realism.expression_jitter = 0.25;
  realism.exif_focal = true;
  exposure_jitter = 0.12;
  noise_sigma = 0.004;
  background = SynthBackground::kClutter;
}

Eigen::Vector3d EstimateHeadCenter(const TriangleMesh& mesh) {
  const Eigen::AlignedBox3f box = mesh.BoundingBox();
  const float top = box.max().y();
  Eigen::AlignedBox3f head;
  for (const auto& v : mesh.vertices) {
    if (v.y() > top - 0.22f) head.extend(v);
  }
  const Eigen::Vector3f c = head.center();
  return Eigen::Vector3d(c.x(), std::max<double>(top - 0.115, box.center().y()), c.z());
}

namespace {

// Two smooth fields along the normals, at most 1 mm, varying over about 10 cm: breathing and
// small shifts of expression for subjects without blendshapes.
std::vector<std::vector<Eigen::Vector3f>> SmoothShapeChanges(TriangleMesh mesh) {
  if (!mesh.HasNormals()) mesh.ComputeVertexNormals();
  std::vector<std::vector<Eigen::Vector3f>> changes(2);
  for (uint32_t k = 0; k < 2; ++k) {
    for (size_t v = 0; v < mesh.vertices.size(); ++v) {
      const float f = 2 * synth_internal::Fbm(mesh.vertices[v], 8.0f, 2, 4242u + k) - 1;
      changes[k].push_back(0.001f * f * mesh.normals[v].normalized());
    }
  }
  return changes;
}

}  // namespace

SynthSubject LoadMeshSubject(const std::string& path) {
  SynthSubject subject;
  subject.mesh = ReadMeshFile(path);
  if (subject.mesh.faces.empty()) {
    ThrowError("Mesh '", path, "' has no faces; synth needs a surface mesh.");
  }
  if (!subject.mesh.HasTexture() && !subject.mesh.HasColors()) {
    ThrowError("Mesh '", path, "' has neither a texture (UVs and map_Kd) nor vertex colours; ",
               "synth needs an appearance to render.");
  }
  subject.description = path;
  subject.head_center = EstimateHeadCenter(subject.mesh);
  subject.shape_changes = SmoothShapeChanges(subject.mesh);
  return subject;
}

SynthSubject MakeBuiltinSubject() {
  SynthSubject subject;
  subject.mesh = MakeProceduralHead();
  subject.description = "built-in procedural head";
  subject.head_center = Eigen::Vector3d::Zero();
  subject.shape_changes = SmoothShapeChanges(subject.mesh);
  return subject;
}

SparseModel MakeArcCameras(const SynthOptions& o, const Eigen::Vector3d& head_center) {
  SparseModel model;
  const Camera camera = MakeCamera(o);
  model.cameras[camera.camera_id] = camera;
  std::mt19937 rng(o.seed);
  std::uniform_real_distribution<double> jitter(-o.elevation_jitter_deg, o.elevation_jitter_deg);
  for (int i = 0; i < o.views; ++i) {
    const double azimuth =
        (o.views == 1 ? 0.0 : -0.5 * o.arc_deg + o.arc_deg * i / (o.views - 1)) * kDegToRad;
    const double elevation = jitter(rng) * kDegToRad;
    const Eigen::Vector3d eye =
        head_center + o.distance * Eigen::Vector3d(std::sin(azimuth) * std::cos(elevation),
                                                   std::sin(elevation),
                                                   std::cos(azimuth) * std::cos(elevation));
    Image image;
    image.image_id = i + 1;
    image.camera_id = camera.camera_id;
    image.name = ViewName(i, o);
    image.cam_from_world = LookAt(eye, head_center, Eigen::Vector3d::UnitY());
    model.images[image.image_id] = image;
  }
  return model;
}

SparseModel ReadRigCameras(const SynthOptions& o) {
  SparseModel model = ReadSparseModel(o.rig_cameras);
  if (model.images.empty()) ThrowError("synth: the rig '", o.rig_cameras, "' has no images.");
  if (model.cameras.size() != 1) {
    ThrowError("synth: the rig '", o.rig_cameras, "' has ", model.cameras.size(),
               " camera models; synth renders a rig of one shared camera model.");
  }
  model.points3D.clear();
  for (auto& [id, image] : model.images) image.points2D.clear();
  return model;
}

SynthSummary RunSynth(const SynthOptions& o, const SynthSubject& subject) {
  o.Check();
  const auto start = std::chrono::steady_clock::now();
  StagingDir out(o.out_dir);
  for (const char* dir :
       {"images", "sparse", "truth", "truth/depth_maps", "truth/masks", "truth/sparse_subject"}) {
    CreateDirs(out.Path(dir));
  }
  const bool has_face_region = !subject.face_region.empty();
  if (has_face_region) CreateDirs(out.Path("truth/face_masks"));

  const SparseModel model =
      o.rig_cameras.empty() ? MakeArcCameras(o, subject.head_center) : ReadRigCameras(o);
  const Camera& camera = model.cameras.begin()->second;
  auto renderer = CreateRenderer(RendererType::kEmbree, subject.mesh, o.lighting);

  const PhotoRealism& realism = o.realism;
  const bool shaded = realism.specular > 0 || realism.subsurface > 0 || realism.environment;
  const bool varied = realism.expression_jitter > 0 && !subject.shape_changes.empty();
  RenderOptions surface_options = o.lighting;
  surface_options.surface_buffers = shaded;
  std::unique_ptr<Renderer> shared_renderer;
  std::unique_ptr<RayCaster> shared_caster;
  if (!varied) {
    shared_renderer = CreateRenderer(RendererType::kEmbree, subject.mesh, surface_options);
    if (shaded && realism.environment) shared_caster = std::make_unique<RayCaster>(subject.mesh);
  }
  nlohmann::json shots = nlohmann::json::array();
  // The cameras as the moving subject saw them: the frame of the truth mesh and depth maps.
  SparseModel subject_cameras = model;
  Progress progress("synth views", model.images.size());
  for (const auto& [id, image] : model.images) {
    std::mt19937 rng(o.seed * 7919u + static_cast<uint32_t>(id));
    // The shot: the subject where it is at this moment, with this expression.
    const Rigid3d world_from_subject =
        synth_internal::SubjectMotion(o, camera, subject.head_center, rng);
    const Rigid3d cam_from_subject = image.cam_from_world * world_from_subject;
    subject_cameras.images.at(id).cam_from_world = cam_from_subject;
    std::unique_ptr<Renderer> own_renderer;
    std::unique_ptr<RayCaster> own_caster;
    std::vector<double> weights;
    if (varied) {
      TriangleMesh shot_mesh = subject.mesh;
      std::uniform_real_distribution<double> unit(0, 1);
      for (const auto& change : subject.shape_changes) {
        weights.push_back(realism.expression_jitter * unit(rng));
        for (size_t v = 0; v < shot_mesh.vertices.size(); ++v) {
          shot_mesh.vertices[v] += static_cast<float>(weights.back()) * change[v];
        }
      }
      shot_mesh.normals.clear();
      shot_mesh.ComputeVertexNormals();
      own_renderer = CreateRenderer(RendererType::kEmbree, shot_mesh, surface_options);
      if (shaded && realism.environment) own_caster = std::make_unique<RayCaster>(shot_mesh);
    }
    Renderer& renderer = varied ? *own_renderer : *shared_renderer;
    const RayCaster* caster = varied ? own_caster.get() : shared_caster.get();
    // The truth at the pixel centres; the photo from the samples over each pixel's area.
    const RenderResult r = renderer.Render(camera, cam_from_subject);
    const int s = o.supersample;
    const Camera fine = s == 1 ? camera : ResizeCamera(camera, s * camera.width, s * camera.height);
    const RenderResult fine_render = s == 1 ? r : renderer.Render(fine, cam_from_subject);
    cv::Mat color =
        shaded ? synth_internal::ShadePhoto(o, fine_render, fine, cam_from_subject, caster)
               : fine_render.color.clone();
    // The room stays where it is: the background follows the camera, not the subject.
    synth_internal::FillBackground(o, fine, image.cam_from_world, fine_render.mask,
                                   subject.head_center, &color);
    // An exact box mean for an integer factor.
    if (s > 1) cv::resize(color, color, {camera.width, camera.height}, 0, 0, cv::INTER_AREA);
    const synth_internal::DevelopedPhoto photo = synth_internal::DevelopPhoto(o, color, rng);
    WriteFileAtomic(out.Path("images/" + image.name), photo.bytes);
    WriteDenseMapFile(r.depth, out.Path("truth/depth_maps/" + image.name + ".geometric.bin"));
    const std::string stem = FileStem(image.name);
    WriteImage(out.Path("truth/masks/" + stem + ".png"), r.mask);
    if (has_face_region) {
      cv::Mat face(r.mask.size(), CV_8U, cv::Scalar(0));
      for (int y = 0; y < camera.height; ++y) {
        for (int x = 0; x < camera.width; ++x) {
          const int f = r.face_id.at<int>(y, x);
          if (f >= 0 && subject.face_region[f]) face.at<uint8_t>(y, x) = 255;
        }
      }
      WriteImage(out.Path("truth/face_masks/" + stem + ".png"), face);
    }
    if (realism.Any()) {
      const Eigen::Quaterniond& q = world_from_subject.rotation;
      shots.push_back({{"name", image.name},
                       {"subject_motion_deg", 2 * std::acos(std::min(1.0, std::abs(q.w()))) * 180 / M_PI},
                       {"subject_shift_mm", 1000 * (world_from_subject * subject.head_center -
                                                    subject.head_center).norm()},
                       {"shape_weights", weights},
                       {"defocus_px", photo.defocus_px},
                       {"gain_bgr", {photo.gain[0], photo.gain[1], photo.gain[2]}},
                       {"jpeg_quality", photo.jpeg_quality}});
    }
    progress.Tick();
  }
  progress.Finish();
  WriteSparseModelText(model, out.Path("sparse"));
  WriteSparseModelText(subject_cameras, out.Path("truth/sparse_subject"));

  TriangleMesh truth_mesh = subject.mesh;
  if (truth_mesh.HasTexture() && truth_mesh.texture_name.empty()) truth_mesh.texture_name = "mesh.png";
  WriteObjFile(truth_mesh, out.Path("truth/mesh.obj"));

  nlohmann::json calibration = nlohmann::json::array();
  if (o.calibration_views > 0) {
    CreateDirs(out.Path("calibration"));
    std::mt19937 rng(o.seed + 99991u);
    Progress board_progress("synth boards", o.calibration_views);
    for (int i = 0; i < o.calibration_views; ++i) {
      BoardShot shot = RenderBoard(o, camera, rng);
      char name[32];
      std::snprintf(name, sizeof(name), "board_%02d.png", i);
      std::mt19937 dev_rng(o.seed * 104729u + i);
      // The chessboards: the same lens and sensor, a steady exposure, no compression.
      SynthOptions develop = o;
      develop.exposure_jitter = 0;
      develop.realism.white_balance_jitter = 0;
      develop.realism.jpeg_quality_min = develop.realism.jpeg_quality_max = 0;
      WriteFileAtomic(out.Path(std::string("calibration/") + name),
                      synth_internal::DevelopPhoto(develop, shot.image, dev_rng).bytes);
      calibration.push_back({{"name", name}, {"cam_from_board", PoseJson(shot.cam_from_board)}});
      board_progress.Tick();
    }
    board_progress.Finish();
    nlohmann::json board = {{"inner_corners", {o.board_columns, o.board_rows}},
                            {"square_m", o.board_square},
                            {"origin", "first outer corner of the squares; board plane z = 0"},
                            {"images", calibration}};
    WriteFileAtomic(out.Path("calibration/board.json"), board.dump(2) + "\n");
  }

  nlohmann::json truth = synth_internal::TruthJson(o, camera, subject);
  truth["depth_maps"] =
      "depth_maps/NAME.geometric.bin (COLMAP dense format, z in metres, 0 = none)";
  truth["masks"] = "masks/NAME.png (subject coverage)";
  truth["sparse_subject"] =
      "sparse_subject/ (each shot's camera relative to the subject as it stood then; equal to "
      "../sparse unless the subject moves)";
  if (!shots.empty()) truth["shots"] = shots;
  if (has_face_region) truth["face_masks"] = "face_masks/NAME.png (model face region)";
  WriteFileAtomic(out.Path("truth/truth.json"), truth.dump(2) + "\n");
  out.Commit();

  SynthSummary summary;
  summary.views = static_cast<int>(model.images.size());
  summary.calibration_views = o.calibration_views;
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return summary;
}

}  // namespace facemvs
