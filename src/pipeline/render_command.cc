#include <opencv2/imgproc.hpp>
#include <set>

#include "facemvs/core/camera_json.h"
#include "facemvs/core/dense_io.h"
#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/mesh_io.h"
#include "facemvs/core/progress.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/pipeline/commands.h"

namespace facemvs {

void RenderCommandOptions::Check() const {
  if (mesh_path.empty()) ThrowError("render needs --mesh.");
  if (workspace.empty() && sparse_dir.empty()) ThrowError("render needs --workspace or --sparse.");
  if (out_dir.empty()) ThrowError("render needs --out.");
  if (supersample < 1 || supersample > 4) ThrowError("--supersample must be 1 to 4.");
  render.Check();
}

namespace {

// The render at s x s samples per pixel, box-filtered back to the camera's size (see
// RenderCommandOptions::supersample).
RenderResult RenderAreaSampled(Renderer& renderer, const Camera& camera,
                               const Rigid3d& cam_from_world, int s) {
  if (s == 1) return renderer.Render(camera, cam_from_world);
  const RenderResult fine =
      renderer.Render(ResizeCamera(camera, camera.width * s, camera.height * s), cam_from_world);
  const cv::Size size(camera.width, camera.height);
  RenderResult r;
  // An exact box mean for an integer factor.
  cv::resize(fine.color, r.color, size, 0, 0, cv::INTER_AREA);
  cv::Mat hit, covered;
  fine.mask.convertTo(hit, CV_32F, 1.0 / 255);
  cv::resize(hit, covered, size, 0, 0, cv::INTER_AREA);
  r.mask = covered >= 0.5f;
  r.depth = cv::Mat(size, CV_32F, cv::Scalar(0));
  for (int y = 0; y < size.height; ++y) {
    for (int x = 0; x < size.width; ++x) {
      if (!r.mask.at<uint8_t>(y, x)) continue;
      float nearest = 0;
      for (int dy = 0; dy < s; ++dy) {
        for (int dx = 0; dx < s; ++dx) {
          const float d = fine.depth.at<float>(s * y + dy, s * x + dx);
          if (d > 0 && (nearest == 0 || d < nearest)) nearest = d;
        }
      }
      r.depth.at<float>(y, x) = nearest;
    }
  }
  return r;
}

}  // namespace

int RunRender(const RenderCommandOptions& options) {
  options.Check();
  const std::string sparse =
      options.sparse_dir.empty() ? JoinPath(options.workspace, "sparse") : options.sparse_dir;
  const SparseModel model = ReadSparseModelText(sparse);
  if (model.images.empty()) ThrowError("The model in '", sparse, "' has no images to render.");
  const TriangleMesh mesh = ReadMeshFile(options.mesh_path);
  if (mesh.faces.empty()) {
    ThrowError("Mesh '", options.mesh_path, "' has no faces; render needs a surface.");
  }
  EnsureWritableDir(options.out_dir);
  CreateDirs(JoinPath(options.out_dir, "masks"));
  CreateDirs(JoinPath(options.out_dir, "depth_maps"));
  const std::set<std::string> only(options.only.begin(), options.only.end());
  auto renderer = CreateRenderer(options.renderer, mesh, options.render);
  Progress progress("render", only.empty() ? model.images.size() : only.size());
  int rendered = 0;
  for (const auto& [id, image] : model.images) {
    if (!only.empty() && !only.count(image.name)) continue;
    const RenderResult r = RenderAreaSampled(*renderer, model.CameraOf(image),
                                             image.cam_from_world, options.supersample);
    const std::string png = FileStem(image.name) + ".png";
    WriteImage(JoinPath(options.out_dir, png), r.color);
    WriteImage(JoinPath(options.out_dir, "masks/" + png), r.mask);
    WriteDenseMapFile(r.depth,
                      JoinPath(options.out_dir, "depth_maps/" + image.name + ".geometric.bin"));
    ++rendered;
    progress.Tick();
  }
  progress.Finish();
  if (!only.empty() && rendered != static_cast<int>(only.size())) {
    ThrowError("Some requested views are not in '", sparse, "'; check the names given.");
  }
  return rendered;
}

}  // namespace facemvs
