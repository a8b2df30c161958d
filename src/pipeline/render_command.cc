#include <set>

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
  render.Check();
}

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
    const RenderResult r = renderer->Render(model.CameraOf(image), image.cam_from_world);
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
