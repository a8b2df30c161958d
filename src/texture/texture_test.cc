#include "facemvs/texture/texture.h"

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "expect_error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/mesh_io.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/eval/image_metrics.h"
#include "facemvs/mesh/reconstruct.h"
#include "facemvs/mvs/depth_stage.h"
#include "facemvs/mvs/fusion.h"
#include "facemvs/render/renderer.h"
#include "facemvs/synth/synth.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

// A hemisphere of radius 0.1 m, about 1 mm triangles.
TriangleMesh HemisphereMesh() {
  TriangleMesh m;
  const int rings = 80, segments = 240;
  for (int r = 0; r <= rings; ++r) {
    const double theta = 0.5 * M_PI * r / rings;
    for (int s = 0; s < segments; ++s) {
      const double phi = 2 * M_PI * s / segments;
      m.vertices.emplace_back(0.1 * std::sin(theta) * std::cos(phi), 0.1 * std::sin(theta) * std::sin(phi),
                              0.1 * std::cos(theta));
    }
  }
  for (int r = 0; r < rings; ++r) {
    for (int s = 0; s < segments; ++s) {
      const int a = r * segments + s, b = r * segments + (s + 1) % segments;
      const int c = a + segments, d = b + segments;
      if (r > 0) m.faces.emplace_back(a, c, b);
      m.faces.emplace_back(b, c, d);
    }
  }
  m.ComputeVertexNormals();
  return m;
}

double TriangleArea2(const Eigen::Vector2f& a, const Eigen::Vector2f& b, const Eigen::Vector2f& c) {
  return 0.5 * ((b - a).x() * (c - a).y() - (b - a).y() * (c - a).x());
}

// Charts from six normal directions (as six views would give): every chart flattened
// conformally, no texel shared by two charts, area kept within a few percent.
TEST(Texture, AtlasOnHemisphere) {
  const TriangleMesh mesh = HemisphereMesh();
  std::vector<int> label(mesh.faces.size());
  for (size_t f = 0; f < mesh.faces.size(); ++f) {
    const Eigen::Vector3f c = mesh.vertices[mesh.faces[f][0]] + mesh.vertices[mesh.faces[f][1]] +
                              mesh.vertices[mesh.faces[f][2]];
    const double az = std::atan2(c.y(), c.x());
    label[f] = c.normalized().z() > 0.8 ? 5 : static_cast<int>(std::floor((az + M_PI) / (2 * M_PI) * 5)) % 5;
  }
  const auto charts = SegmentCharts(mesh, label);
  AtlasOptions o;
  o.texels_per_metre = 4000;
  const UvAtlas atlas = BuildAtlas(mesh, charts, o);
  std::printf("hemisphere: %d charts (%d conformal), atlas %d^2, %.0f%% used, %ld flipped\n",
              atlas.charts, atlas.conformal_charts, atlas.size, 100 * atlas.coverage,
              long(atlas.flipped_faces));
  EXPECT_GE(atlas.charts, 6);  // the polar cap may be cut into a disc
  EXPECT_LE(atlas.charts, 8);
  EXPECT_EQ(atlas.conformal_charts, atlas.charts);
  EXPECT_EQ(atlas.flipped_faces, 0);
  EXPECT_GE(atlas.coverage, 0.4);
  // Texel ownership: rasterize every face's UV triangle; no texel may belong to two charts.
  const int n = atlas.size;
  cv::Mat owner(n, n, CV_32S, cv::Scalar(-1));
  int64_t conflicts = 0;
  std::vector<double> stretch;
  for (size_t f = 0; f < mesh.faces.size(); ++f) {
    Eigen::Vector2f q[3];
    for (int k = 0; k < 3; ++k) {
      const Eigen::Vector2f t = atlas.texcoords[atlas.face_texcoords[f][k]];
      ASSERT_TRUE(t.x() > 0 && t.x() < 1 && t.y() > 0 && t.y() < 1);
      q[k] = Eigen::Vector2f(t.x() * n, (1 - t.y()) * n);
    }
    const double area_uv = std::abs(TriangleArea2(q[0], q[1], q[2]));
    const auto& v = mesh.vertices;
    const double area3 = 0.5 * (v[mesh.faces[f][1]] - v[mesh.faces[f][0]])
                                   .cross(v[mesh.faces[f][2]] - v[mesh.faces[f][0]]).norm();
    stretch.push_back(area_uv / (area3 * atlas.texels_per_metre * atlas.texels_per_metre));
    for (int y = 0; y < n; ++y) {
      const float cy = y + 0.5f;
      if (cy < std::min({q[0].y(), q[1].y(), q[2].y()}) || cy > std::max({q[0].y(), q[1].y(), q[2].y()})) continue;
      for (int x = static_cast<int>(std::min({q[0].x(), q[1].x(), q[2].x()}));
           x <= static_cast<int>(std::max({q[0].x(), q[1].x(), q[2].x()})); ++x) {
        const Eigen::Vector2f s(x + 0.5f, cy);
        const double a = TriangleArea2(q[1], q[2], s), b = TriangleArea2(q[2], q[0], s),
                     c = TriangleArea2(q[0], q[1], s);
        if (!((a >= 0 && b >= 0 && c >= 0) || (a <= 0 && b <= 0 && c <= 0))) continue;
        int& o = owner.at<int>(y, x);
        if (o >= 0 && o != atlas.face_chart[f]) ++conflicts;
        o = atlas.face_chart[f];
      }
    }
  }
  EXPECT_EQ(conflicts, 0);
  std::sort(stretch.begin(), stretch.end());
  std::printf("area stretch: median %.3f, p5 %.3f, p95 %.3f\n", stretch[stretch.size() / 2],
              stretch[stretch.size() / 20], stretch[stretch.size() * 19 / 20]);
  EXPECT_NEAR(stretch[stretch.size() / 2], 1.0, 0.1);
  EXPECT_GE(stretch[stretch.size() / 20], 0.6);
  EXPECT_LE(stretch[stretch.size() * 19 / 20], 1.6);
}

struct HeldOut {
  double psnr_embree = 0, ssim_embree = 0, psnr_osmesa = 0, ssim_osmesa = 0;
};

// Renders the textured mesh (albedo only) into held-out cameras; PSNR and SSIM inside the
// true face masks, medians over the views.
HeldOut MeasureHeldOut(const TriangleMesh& textured, const SparseModel& cams, const fs::path& capture) {
  HeldOut h;
  RenderOptions ro;
  ro.unlit = true;
  for (RendererType type : {RendererType::kEmbree, RendererType::kOSMesa}) {
    auto renderer = CreateRenderer(type, textured, ro);
    std::vector<double> psnr, ssim;
    for (const auto& [id, image] : cams.images) {
      const RenderResult r = renderer->Render(cams.CameraOf(image), image.cam_from_world);
      const cv::Mat photo = ToFloat(ReadImage((capture / "images" / image.name).string()));
      cv::Mat mask = ReadGrayImage((capture / "truth/masks" / (FileStem(image.name) + ".png")).string());
      mask = mask & r.mask;
      psnr.push_back(ComputePsnr(photo, r.color, mask));
      ssim.push_back(ComputeSsim(photo, r.color, mask));
    }
    std::sort(psnr.begin(), psnr.end());
    std::sort(ssim.begin(), ssim.end());
    const double p = psnr[psnr.size() / 2], s = ssim[ssim.size() / 2];
    (type == RendererType::kEmbree ? h.psnr_embree : h.psnr_osmesa) = p;
    (type == RendererType::kEmbree ? h.ssim_embree : h.ssim_osmesa) = s;
  }
  return h;
}

// Splits a capture's cameras: every fourth view held out.
void SplitViews(const SparseModel& all, SparseModel* kept, SparseModel* held) {
  *kept = all, *held = all;
  int index = 0;
  for (const auto& [id, image] : all.images) {
    (index++ % 4 == 3 ? kept : held)->images.erase(id);
  }
}

std::vector<TextureView> Views(const SparseModel& model, const fs::path& images_dir) {
  std::vector<TextureView> views;
  for (const auto& [id, image] : model.images) {
    TextureView v;
    v.name = image.name;
    v.camera = model.CameraOf(image);
    v.cam_from_world = image.cam_from_world;
    v.image = ToFloat(ReadImage((images_dir / image.name).string()));
    views.push_back(v);
  }
  return views;
}

// The true surface of the built-in head textured from 18 views: what the texture stage alone
// loses, measured in the 6 views it never saw.
TEST(Texture, TrueMeshOfBuiltinHead) {
  const fs::path dir = fs::temp_directory_path() / "texture_builtin";
  fs::remove_all(dir);
  SynthOptions so;
  so.out_dir = dir.string();
  so.calibration_views = 0;
  RunSynth(so, MakeBuiltinSubject());
  SparseModel all = ReadSparseModelText((dir / "sparse").string()), kept, held;
  SplitViews(all, &kept, &held);
  TriangleMesh truth = ReadObjFile((dir / "truth/mesh.obj").string());
  truth.texture = cv::Mat();
  truth.texcoords.clear();
  truth.face_texcoords.clear();
  TextureSummary s;
  const TriangleMesh textured = TextureMesh(truth, Views(kept, dir / "images"), TextureOptions(), &s);
  const HeldOut h = MeasureHeldOut(textured, held, dir);
  std::printf("built-in head, true mesh (%zu faces): %d charts (%d conformal), atlas %d^2, "
              "%.1f texels/mm, unseen %.2f%%, %.1f s (atlas %.1f s); held-out PSNR %.2f / %.2f dB, SSIM %.4f / "
              "%.4f (Embree / OSMesa)\n",
              truth.faces.size(), s.charts, s.conformal_charts, s.atlas_size,
              s.texels_per_metre / 1000, 100 * s.unseen_fraction, s.seconds, s.seconds_atlas, h.psnr_embree,
              h.psnr_osmesa, h.ssim_embree, h.ssim_osmesa);
  EXPECT_TRUE(textured.HasTexture());
  EXPECT_GE(h.psnr_embree, 40.0);
  EXPECT_GE(h.psnr_osmesa, 40.0);
  EXPECT_GE(h.ssim_embree, 0.975);
  EXPECT_GE(h.ssim_osmesa, 0.975);
  fs::remove_all(dir);
}

// Textures of the built-in head from the same 18 cameras, compared in the 6 held-out ones
// up to one global gain (levelling fixes the views relative to each other, not the absolute
// exposure): the median PSNR against the texture from evenly exposed photos.
class UnevenPhotos {
 public:
  UnevenPhotos(const std::string& name, const SynthOptions& uneven)
      : dir_(fs::temp_directory_path() / name) {
    fs::remove_all(dir_);
    SynthOptions so;
    so.calibration_views = 0;
    so.width = 400, so.height = 300;
    so.out_dir = (dir_ / "even").string();
    RunSynth(so, MakeBuiltinSubject());
    SynthOptions su = uneven;
    su.calibration_views = 0;
    su.width = so.width, su.height = so.height;
    su.out_dir = (dir_ / "uneven").string();
    RunSynth(su, MakeBuiltinSubject());
    const SparseModel all = ReadSparseModelText((dir_ / "even/sparse").string());
    SplitViews(all, &kept_, &held_);
    truth_ = ReadObjFile((dir_ / "even/truth/mesh.obj").string());
    truth_.texture = cv::Mat();
    truth_.texcoords.clear();
    truth_.face_texcoords.clear();
    reference_ = TextureMesh(truth_, Views(kept_, dir_ / "even/images"), TextureOptions());
  }
  ~UnevenPhotos() { fs::remove_all(dir_); }

  double Psnr(const TextureOptions& options, TextureSummary* summary) const {
    const TriangleMesh m =
        TextureMesh(truth_, Views(kept_, dir_ / "uneven/images"), options, summary);
    RenderOptions ro;
    ro.unlit = true;
    auto a = CreateRenderer(RendererType::kEmbree, reference_, ro);
    auto b = CreateRenderer(RendererType::kEmbree, m, ro);
    std::vector<double> psnr;
    for (const auto& [id, image] : held_.images) {
      const RenderResult ra = a->Render(held_.CameraOf(image), image.cam_from_world);
      const RenderResult rb = b->Render(held_.CameraOf(image), image.cam_from_world);
      const cv::Mat mask =
          ReadGrayImage((dir_ / "even/truth/masks" / (FileStem(image.name) + ".png")).string()) &
          ra.mask & rb.mask;
      const double gain = cv::mean(ra.color, mask)[1] / cv::mean(rb.color, mask)[1];
      psnr.push_back(ComputePsnr(ra.color, rb.color * gain, mask));
    }
    std::sort(psnr.begin(), psnr.end());
    return psnr[psnr.size() / 2];
  }

 private:
  fs::path dir_;
  SparseModel kept_, held_;
  TriangleMesh truth_, reference_;
};

// Photos whose exposures differ by up to +-20 % (same cameras): with levelling the texture
// matches the one baked from evenly exposed photos much better than without (blotches where
// views change).
TEST(Texture, LevellingEvensOutExposure) {
  SynthOptions uneven;
  uneven.exposure_jitter = 0.2;
  const UnevenPhotos photos("texture_exposure", uneven);
  TextureOptions level, plain;
  plain.level_colors = false;
  TextureSummary sl;
  const double with = photos.Psnr(level, &sl), without = photos.Psnr(plain, nullptr);
  std::printf("exposure +-20%%: gains %.3f-%.3f; against the evenly exposed texture: PSNR %.2f dB "
              "levelled, %.2f dB not\n", sl.gain_min, sl.gain_max, with, without);
  EXPECT_GE(with, 45.0);
  EXPECT_GE(with, without + 10.0);
  EXPECT_LT(sl.gain_min, 0.95);
  EXPECT_GT(sl.gain_max, 1.05);
}

// A lens that loses 30 % at the corners (synth's falloff, as the Buddha photos' 20-25 %) on
// top of the exposures: the shared vignetting term takes it out of the texture, where gains
// alone leave each view's darker rim wherever it is blended in.
TEST(Texture, LevellingUndoesVignetting) {
  SynthOptions uneven;
  uneven.exposure_jitter = 0.2;
  uneven.realism.vignetting = 0.3;
  const UnevenPhotos photos("texture_vignetting", uneven);
  TextureOptions with_lens, gains_only;
  gains_only.vignetting = false;
  TextureSummary sv, sg;
  const double with = photos.Psnr(with_lens, &sv), without = photos.Psnr(gains_only, &sg);
  std::printf(
      "exposure +-20%%, vignetting 30%%: PSNR %.2f dB with the lens's falloff "
      "(corner correction %.3f, residual %.4f), %.2f dB with gains only (residual %.4f)\n",
      with, sv.vignetting_corner, sv.level_residual, without, sg.level_residual);
  EXPECT_GE(with, without + 3.0);
  // Synth's corners keep 70 % (a correction of 1.43 there), but the head fills the middle of
  // the frame, where the falloff is a few percent: the one-term model, fitted there,
  // extrapolates a smaller correction to the corners (measured 1.11).
  EXPECT_GT(sv.vignetting_corner, 1.05);
  EXPECT_LT(sv.vignetting_corner, 1.5);
  EXPECT_DOUBLE_EQ(sg.vignetting_corner, 1.0);
}

TEST(Texture, BadInput) {
  const TriangleMesh mesh = HemisphereMesh();
  ExpectErrorContaining([&] { TextureMesh(mesh, {}, TextureOptions()); }, "no views");
  TextureView v;
  v.name = "a.png";
  v.camera = Camera::Create(CameraModel::kPinhole, 64, 48, Intrinsics{60, 60, 32, 24});
  v.image = cv::Mat(10, 10, CV_32FC3);
  ExpectErrorContaining([&] { TextureMesh(mesh, {v}, TextureOptions()); }, "does not match");
  v.image = cv::Mat(48, 64, CV_32FC3, cv::Scalar::all(0.5));
  v.cam_from_world.translation = Eigen::Vector3d(0, 0, -1);  // the mesh is behind the camera
  ExpectErrorContaining([&] { TextureMesh(mesh, {v}, TextureOptions()); }, "no view sees");
  TextureOptions bad;
  bad.views_per_face = 0;
  ExpectErrorContaining([&] { TextureMesh(mesh, {v}, bad); }, "--views");
  TextureStageOptions stage;
  stage.workspace = (fs::temp_directory_path() / "texture_empty").string();
  fs::create_directories(stage.workspace);
  ExpectErrorContaining([&] { RunTextureStage(stage); }, "mesh.ply");
}

// The shared scan, 24 views 800x600 with true cameras, every fourth view held out of every
// stage: depth, fusion, mesh and texture, then the held-out photos against renders.
TEST(Texture, SharedScanHeldOutViews) {
  const std::string scan = std::string(FACEMVS_SHARED_DIR) + "/scans/lee_perry_smith/head.obj";
  if (!FileExists(scan)) GTEST_SKIP() << "shared scan not found at " << scan;
  const fs::path dir = fs::temp_directory_path() / "texture_scan";
  fs::remove_all(dir);
  SynthOptions so;
  so.out_dir = dir.string();
  so.calibration_views = 0;
  RunSynth(so, LoadMeshSubject(scan));
  SparseModel all = ReadSparseModelText((dir / "sparse").string()), kept, held;
  SplitViews(all, &kept, &held);
  WriteSparseModelText(kept, (dir / "sparse").string());
  DepthStageOptions d;
  d.workspace = dir.string();
  RunDepthStage(d);
  FusionOptions f;
  f.workspace = dir.string();
  RunFusion(f);
  const auto start = std::chrono::steady_clock::now();
  MeshStageOptions m;
  m.workspace = dir.string();
  const MeshSummary ms = RunMeshStage(m);
  TextureStageOptions t;
  t.workspace = dir.string();
  const TextureSummary s = RunTextureStage(t);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const TriangleMesh textured = ReadObjFile((dir / "texture/face.obj").string());
  ASSERT_TRUE(textured.HasTexture());
  const HeldOut h = MeasureHeldOut(textured, held, dir);
  std::printf("scan: mesh %ld faces, texture %d charts (%d conformal), atlas %d^2 at %.1f "
              "texels/mm, unseen %.2f%%, gains %.3f-%.3f; mesh %.1f s + texture %.1f s = %.1f s; "
              "held-out PSNR %.2f / %.2f dB, SSIM %.4f / %.4f (Embree / OSMesa)\n",
              long(ms.faces), s.charts, s.conformal_charts, s.atlas_size, s.texels_per_metre / 1000,
              100 * s.unseen_fraction, s.gain_min, s.gain_max, ms.seconds, s.seconds, seconds,
              h.psnr_embree, h.psnr_osmesa, h.ssim_embree, h.ssim_osmesa);
  EXPECT_GE(h.psnr_embree, 32.0);
  EXPECT_GE(h.psnr_osmesa, 32.0);
  EXPECT_GE(h.ssim_embree, 0.95);
  EXPECT_GE(h.ssim_osmesa, 0.95);
  for (const char* file : {"face.obj", "face.mtl", "face.png", "face.glb", "texture.json"}) {
    EXPECT_TRUE(FileExists((dir / "texture" / file).string())) << file;
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace facemvs
