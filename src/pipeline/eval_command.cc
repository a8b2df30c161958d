#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <set>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/logging.h"
#include "facemvs/core/mesh_io.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/eval/camera_metrics.h"
#include "facemvs/eval/image_metrics.h"
#include "facemvs/eval/report.h"
#include "facemvs/pipeline/commands.h"

namespace facemvs {
namespace {

// PSNR of identical images is infinite; JSON has no infinity, so reports cap it.
constexpr double kPsnrCap = 100.0;

std::string FindByStem(const std::string& dir, const std::string& stem) {
  for (const char* ext : {".png", ".jpg", ".jpeg", ".JPG", ".PNG"}) {
    const std::string p = JoinPath(dir, stem + ext);
    if (FileExists(p)) return p;
  }
  return "";
}

nlohmann::json EvaluateImages(const EvalCommandOptions& o) {
  const std::string photos = o.photos_dir.empty() ? JoinPath(o.workspace, "images") : o.photos_dir;
  const std::string renders =
      o.renders_dir.empty() ? JoinPath(o.workspace, "eval/renders") : o.renders_dir;
  if (!DirExists(photos)) ThrowError("Photo folder '", photos, "' does not exist.");
  if (!DirExists(renders)) ThrowError("Render folder '", renders, "' does not exist; run render first.");
  std::set<std::string> stems;
  if (!o.holdout.empty()) {
    for (const auto& n : o.holdout) stems.insert(FileStem(n));
  } else {
    for (const std::string& name : ListDirectory(renders)) {
      const std::string ext = FileExtensionLower(name);
      if (ext == ".png" || ext == ".jpg") stems.insert(FileStem(name));
    }
  }
  if (stems.empty()) ThrowError("No renders found in '", renders, "' to compare with photos.");
  nlohmann::json per_view = nlohmann::json::array();
  double psnr_sum = 0, ssim_sum = 0, coverage_sum = 0, covered_sum = 0, raw_sum = 0;
  for (const std::string& stem : stems) {
    const std::string photo_path = FindByStem(photos, stem);
    const std::string render_path = FindByStem(renders, stem);
    if (photo_path.empty()) ThrowError("No photo named '", stem, ".*' in '", photos, "'.");
    if (render_path.empty()) ThrowError("No render named '", stem, ".*' in '", renders, "'.");
    const cv::Mat photo = ReadImage(photo_path);
    const cv::Mat render = ReadImage(render_path);
    if (photo.size() != render.size()) {
      ThrowError("Photo '", photo_path, "' and render '", render_path, "' differ in size.");
    }
    // What the render covers (its own mask, else its non-black pixels).
    cv::Mat covered;
    const std::string coverage_path = FindByStem(JoinPath(renders, "masks"), stem);
    if (!coverage_path.empty()) {
      covered = ReadGrayImage(coverage_path) > 127;
    } else {
      cv::Mat grey;
      cv::cvtColor(render, grey, cv::COLOR_BGR2GRAY);
      covered = grey > 0;
    }
    if (covered.size() != photo.size()) {
      ThrowError("Render mask '", coverage_path, "' differs in size from its photo.");
    }
    // The evaluation mask: the subject in the photo. Pixels of it the render misses count
    // as errors against the render's background.
    cv::Mat subject(photo.size(), CV_8U, cv::Scalar(255));
    if (!o.masks_dir.empty()) {
      const std::string m = FindByStem(o.masks_dir, stem);
      if (m.empty()) ThrowError("No mask named '", stem, ".png' in '", o.masks_dir, "'.");
      subject = ReadGrayImage(m);
      if (subject.size() != photo.size()) {
        ThrowError("Mask '", m, "' differs in size from its photo '", photo_path, "'.");
      }
      subject = subject > 127;
    }
    const int subject_pixels = cv::countNonZero(subject);
    if (subject_pixels == 0) {
      ThrowError("The evaluation mask of '", stem, "' is empty; check the masks in '",
                 o.masks_dir, "'.");
    }
    const cv::Mat both = subject & covered;
    const int covered_pixels = cv::countNonZero(both);
    // The held-out photo's exposure and white balance are its camera's, which nothing seen
    // in the other photos predicts: one gain per channel, fitted by least squares on the
    // covered pixels (the colour correction of Barron et al., Zip-NeRF, ICCV 2023), is applied
    // to the render first. The uncorrected figure is reported beside it.
    double gain[3] = {1, 1, 1};
    cv::Mat matched = render;
    if (o.match_exposure && covered_pixels > 0) {
      cv::Mat p, r;
      photo.convertTo(p, CV_64FC3);
      render.convertTo(r, CV_64FC3);
      cv::Mat weight;
      both.convertTo(weight, CV_64F, 1.0 / 255);
      std::vector<cv::Mat> pc, rc;
      cv::split(p, pc);
      cv::split(r, rc);
      for (int c = 0; c < 3; ++c) {
        const double rr = cv::sum(rc[c].mul(rc[c]).mul(weight))[0];
        const double pr = cv::sum(pc[c].mul(rc[c]).mul(weight))[0];
        if (rr > 0) gain[c] = std::clamp(pr / rr, 0.25, 4.0);
        rc[c] *= gain[c];
      }
      cv::merge(rc, r);
      matched = cv::Mat();  // not into the render's own pixels
      r.convertTo(matched, CV_8UC3);  // saturates at 255 as the photo does
    }
    const double psnr = std::min(kPsnrCap, ComputePsnr(photo, matched, subject));
    const double psnr_raw = std::min(kPsnrCap, ComputePsnr(photo, render, subject));
    const double ssim = ComputeSsim(photo, matched, subject);
    const double psnr_covered =
        covered_pixels > 0 ? std::min(kPsnrCap, ComputePsnr(photo, matched, both)) : 0.0;
    const double coverage = static_cast<double>(covered_pixels) / subject_pixels;
    per_view.push_back({{"name", stem},
                        {"psnr", psnr},
                        {"ssim", ssim},
                        {"coverage", coverage},
                        {"psnr_covered", psnr_covered},
                        {"psnr_unmatched", psnr_raw},
                        {"exposure_gain_bgr", {gain[0], gain[1], gain[2]}},
                        {"pixels", subject_pixels},
                        {"covered_pixels", covered_pixels}});
    raw_sum += psnr_raw;
    psnr_sum += psnr;
    ssim_sum += ssim;
    coverage_sum += coverage;
    covered_sum += psnr_covered;
  }
  const double n = static_cast<double>(per_view.size());
  return {{"psnr_mean", psnr_sum / n},
          {"ssim_mean", ssim_sum / n},
          {"coverage_mean", coverage_sum / n},
          {"psnr_covered_mean", covered_sum / n},
          {"psnr_unmatched_mean", raw_sum / n},
          {"exposure_matched", o.match_exposure},
          {"mask", o.masks_dir.empty() ? "the whole photo" : o.masks_dir},
          {"views", per_view.size()},
          {"psnr_cap_db", kPsnrCap},
          {"per_view", per_view}};
}

nlohmann::json EvaluateGeometryCommand(const EvalCommandOptions& o) {
  const TriangleMesh reference = ReadMeshFile(o.reference_mesh);
  TriangleMesh target = ReadMeshFile(o.target);
  SparseModel cameras;
  const SparseModel* cameras_ptr = nullptr;
  std::string cameras_dir = o.cameras_dir;
  if (cameras_dir.empty() && !o.workspace.empty()) cameras_dir = JoinPath(o.workspace, "sparse");
  if (!cameras_dir.empty()) {
    cameras = ReadSparseModelText(cameras_dir);
    cameras_ptr = &cameras;
  }
  nlohmann::json alignment = {{"mode", o.align}};
  if (o.align == "cameras" || o.align == "cameras+icp") {
    std::string estimated = o.estimated_cameras_dir;
    if (estimated.empty() && !o.workspace.empty()) estimated = JoinPath(o.workspace, "sparse");
    if (estimated.empty() || cameras_dir.empty()) {
      ThrowError("--align cameras needs the true cameras (--cameras) and the estimated ones ",
                 "(--estimated-cameras or the workspace's sparse model).");
    }
    const Sim3d sim = AlignCameraCenters(ReadSparseModelText(estimated), cameras);
    TransformMesh(sim, &target);
    alignment["scale"] = sim.scale;
  }
  if (o.align == "cameras+icp") {
    // A reconstruction too far off for ICP is still scored, in the cameras' alignment.
    try {
      const Sim3d icp = RefineAlignmentToReference(reference, target, cameras_ptr, o.geometry);
      TransformMesh(icp, &target);
      alignment["icp_scale"] = icp.scale;
      alignment["icp_rotation_deg"] =
          icp.rotation.angularDistance(Eigen::Quaterniond::Identity()) * 180 / M_PI;
      alignment["icp_translation_mm"] = 1000 * icp.translation.norm();
    } catch (const Error& e) {
      LogWarning("eval: ", e.what(), " Scored in the cameras' alignment.");
      alignment["icp"] = std::string("not applied: ") + e.what();
    }
  }
  GeometryEvalOptions geometry = o.geometry;
  geometry.keep_missed = !o.missed_ply.empty();
  const GeometryMetrics m = EvaluateGeometry(reference, target, cameras_ptr, geometry);
  nlohmann::json g = m.ToJson(o.geometry);
  if (!o.missed_ply.empty()) {
    TriangleMesh missed;
    for (const auto& p : m.missed) missed.vertices.push_back(p.cast<float>());
    WritePlyFile(missed, o.missed_ply);
    g["missed_points"] = o.missed_ply;
  }
  g["reference"] = o.reference_mesh;
  g["target"] = o.target;
  g["alignment"] = alignment;
  return g;
}

}  // namespace

void EvalCommandOptions::Check() const {
  const bool images = !photos_dir.empty() || !renders_dir.empty();
  const bool wants_geometry = !reference_mesh.empty() || !target.empty();
  const bool wants_cameras = !cameras_dir.empty() && !estimated_cameras_dir.empty();
  if (!images && !wants_geometry && !wants_cameras && workspace.empty()) {
    ThrowError("eval needs --photos and --renders, or --reference and --target, or --workspace.");
  }
  if (wants_geometry && (reference_mesh.empty() || target.empty())) {
    ThrowError("Geometry evaluation needs both --reference and --target.");
  }
  if (align != "none" && align != "cameras" && align != "cameras+icp") {
    ThrowError("--align must be none, cameras or cameras+icp.");
  }
  if (out_json.empty() && workspace.empty()) ThrowError("eval needs --out (or --workspace).");
  geometry.Check();
}

nlohmann::json RunEval(const EvalCommandOptions& o) {
  o.Check();
  nlohmann::json report = nlohmann::json::object();
  const bool geometry = !o.reference_mesh.empty();
  const bool images = !o.photos_dir.empty() || !o.renders_dir.empty() ||
                      (!o.workspace.empty() && DirExists(JoinPath(o.workspace, "eval/renders")));
  const bool cameras = !o.cameras_dir.empty() && !o.estimated_cameras_dir.empty();
  if (images) report["images"] = EvaluateImages(o);
  if (geometry) report["geometry"] = EvaluateGeometryCommand(o);
  if (cameras) {
    report["cameras"] = CompareCameras(ReadSparseModelText(o.estimated_cameras_dir),
                                       ReadSparseModelText(o.cameras_dir))
                            .ToJson();
  }
  if (!images && !geometry && !cameras) {
    ThrowError("Nothing to evaluate: no renders, no --reference and no --estimated-cameras.");
  }
  const std::string json_path =
      o.out_json.empty() ? JoinPath(o.workspace, "eval/report.json") : o.out_json;
  std::string html_path = o.out_html;
  if (html_path.empty()) {
    html_path = JoinPath(ParentPath(json_path), FileStem(json_path) + ".html");
  }
  const std::string parent = ParentPath(json_path);
  if (!parent.empty()) EnsureWritableDir(parent);
  WriteReport(report, json_path, html_path);
  return report;
}

}  // namespace facemvs
