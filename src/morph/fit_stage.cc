#include "facemvs/morph/fit_stage.h"

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "facemvs/core/dense_io.h"
#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/logging.h"
#include "facemvs/core/mesh_io.h"
#include "facemvs/core/sparse_model.h"

namespace facemvs {
namespace {

bool IsBinaryModel(const std::string& dir) {
  return !FileExists(JoinPath(dir, "cameras.txt")) && FileExists(JoinPath(dir, "cameras.bin"));
}

void ScaleSparse(const std::string& dir, double factor) {
  if (!FileExists(JoinPath(dir, "cameras.txt")) && !FileExists(JoinPath(dir, "cameras.bin"))) {
    return;
  }
  SparseModel model = ReadSparseModel(dir);
  for (auto& [id, image] : model.images) image.cam_from_world.translation *= factor;
  for (auto& [id, point] : model.points3D) point.xyz *= factor;
  if (IsBinaryModel(dir)) {
    WriteSparseModelBinary(model, dir);
  } else {
    WriteSparseModelText(model, dir);
  }
}

void ScaleCloud(const std::string& path, double factor) {
  if (!FileExists(path)) return;
  TriangleMesh mesh = ReadMeshFile(path);
  for (auto& v : mesh.vertices) v *= static_cast<float>(factor);
  WriteMeshFile(mesh, path);
}

}  // namespace

void FitStageOptions::Check() const {
  if (workspace.empty()) ThrowError("fit needs --workspace.");
  if (scale_from != "none" && scale_from != "model") {
    ThrowError("--scale-from must be model or none, not '", scale_from, "'.");
  }
  fit.Check();
  regularize.Check();
}

void ScaleWorkspace(const std::string& ws, double factor) {
  FACEMVS_CHECK(factor > 0 && std::isfinite(factor));
  ScaleSparse(JoinPath(ws, "sparse"), factor);
  ScaleSparse(JoinPath(ws, "dense/sparse"), factor);
  const std::string depth_dir = JoinPath(ws, "dense/stereo/depth_maps");
  for (const std::string& name : ListDirectory(depth_dir)) {
    if (name.size() < 4 || name.substr(name.size() - 4) != ".bin") continue;
    const std::string path = JoinPath(depth_dir, name);
    WriteDenseMapFile(ReadDenseMapFile(path) * factor, path);
  }
  const std::string lm = JoinPath(ws, "landmarks3d.txt");
  if (FileExists(lm)) {
    std::vector<Landmark3D> landmarks = ReadLandmarks3D(lm);
    for (auto& l : landmarks) l.point *= factor;
    WriteLandmarks3D(landmarks, ReadSparseModel(JoinPath(ws, "sparse")), lm);
  }
  ScaleCloud(JoinPath(ws, "fused.ply"), factor);
  ScaleCloud(JoinPath(ws, "fused_regularized.ply"), factor);
  // The camera sets kept under eval/ (`run`'s held-out views) share the workspace's frame:
  // left as they were, their renders would look at the scaled mesh from the old distances.
  std::error_code error;
  for (const auto& entry : std::filesystem::directory_iterator(JoinPath(ws, "eval"), error)) {
    if (entry.is_directory(error)) ScaleSparse(entry.path().string(), factor);
  }
}

FitStageSummary RunFitStage(const FitStageOptions& o) {
  o.Check();
  const auto start = std::chrono::steady_clock::now();
  const std::string model_path = ResolveModelPath(o.model_path);
  if (model_path.empty()) {
    ThrowError(
        "fit needs a face model: pass --model FILE.h5 (the shipped model was not found "
        "and FACEMVS_MODEL is unset or 'none').");
  }
  MorphableModelOptions mo;
  const MorphableModel model = LoadMorphableModel(model_path, mo);
  const std::string lm_path = JoinPath(o.workspace, "landmarks3d.txt");
  if (!FileExists(lm_path)) {
    ThrowError("fit: '", lm_path, "' is missing; run 'facemvs landmarks' first.");
  }
  FitInput input;
  input.landmarks = ReadLandmarks3D(lm_path);
  const std::string fused = JoinPath(o.workspace, "fused.ply");
  FitStageSummary summary;
  if (FileExists(fused)) {
    input.points = ReadPlyFile(fused);
    summary.used_points = true;
  }
  summary.fit = FitMorphableModel(model, input, o.fit);
  if (!summary.used_points) {
    LogWarning("fit: no fused.ply in '", o.workspace, "'; fitted the 3D landmarks alone");
  }
  const FitResult& fit = summary.fit;
  LogInfo("fit: scale ", fit.world_from_model.scale, " +- ", fit.scale_stddev, ", landmark RMS ",
          1000 * fit.landmark_rms, " mm, point RMS ", 1000 * fit.point_rms, " -> ",
          1000 * fit.refined_point_rms, " mm over ", fit.correspondences, " matches");

  const std::string dir = JoinPath(o.workspace, "fit");
  CreateDirs(dir);
  TriangleMesh cloud;
  if (summary.used_points && o.regularize_cloud) {
    cloud = RegularizeCloud(model, fit, input.points, o.regularize, &summary.regularize);
  }
  // Metric scale: the fitted model is metric, so the workspace is multiplied by 1/s.
  double factor = 1;
  FitResult written = fit;
  if (o.scale_from == "model") {
    factor = 1 / fit.world_from_model.scale;
    ScaleWorkspace(o.workspace, factor);
    written.world_from_model.scale = 1;
    written.world_from_model.translation *= factor;
    for (auto& v : cloud.vertices) v *= static_cast<float>(factor);
  }
  summary.applied_scale = factor;
  if (!cloud.vertices.empty()) WritePlyFile(cloud, JoinPath(o.workspace, "fused_regularized.ply"));
  const TriangleMesh mesh = FittedWorldMesh(model, written, true);
  WriteObjFile(mesh, JoinPath(dir, "face_3dmm.obj"));
  std::vector<Landmark3D> model_landmarks;
  for (int id = 0; id < 68; ++id) {
    Landmark3D l;
    l.id = id;
    l.point = mesh.vertices[model.landmarks_ibug68[id]].cast<double>();
    model_landmarks.push_back(l);
  }
  WriteLandmarks3D(model_landmarks, SparseModel(), JoinPath(dir, "landmarks3d_3dmm.txt"));

  const Eigen::Quaterniond& q = written.world_from_model.rotation;
  nlohmann::json j = {
      {"model", model_path},
      {"scale", fit.world_from_model.scale},
      {"scale_stddev", fit.scale_stddev},
      {"scale_from", o.scale_from},
      {"applied_scale_factor", factor},
      {"world_from_model",
       {{"scale", written.world_from_model.scale},
        {"rotation_wxyz", {q.w(), q.x(), q.y(), q.z()}},
        {"translation",
         {written.world_from_model.translation.x(), written.world_from_model.translation.y(),
          written.world_from_model.translation.z()}}}},
      {"identity", std::vector<double>(fit.identity.data(), fit.identity.data() + fit.identity.size())},
      {"expression",
       std::vector<double>(fit.expression.data(), fit.expression.data() + fit.expression.size())},
      {"landmarks", {{"given", input.landmarks.size()}, {"inliers", fit.landmark_inliers},
                     {"rms_mm", 1000 * fit.landmark_rms}}},
      {"points", {{"used", summary.used_points}, {"matched", fit.correspondences},
                  {"rms_mm", 1000 * fit.point_rms}, {"refined_rms_mm", 1000 * fit.refined_point_rms}}},
      {"landmark_vertex_ids", model.landmarks_ibug68},
      {"regularize", {{"input", summary.regularize.input_points},
                      {"dropped", summary.regularize.dropped},
                      {"added", summary.regularize.added},
                      {"output", summary.regularize.output_points}}},
      {"seconds", fit.seconds}};
  WriteFileAtomic(JoinPath(dir, "fit.json"), j.dump(2) + "\n");
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return summary;
}

}  // namespace facemvs
