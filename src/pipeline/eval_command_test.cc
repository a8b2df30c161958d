// The held-out measure must not flatter: a mesh that misses half the face scores lower than
// the whole one, its coverage says how much it misses.
#include "facemvs/pipeline/commands.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>

#include "facemvs/core/mesh_io.h"
#include "facemvs/synth/synth.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

struct Scores {
  double psnr = 0, coverage = 0;
};

Scores Measure(const fs::path& capture, const std::string& mesh, const fs::path& out) {
  RenderCommandOptions r;
  r.mesh_path = mesh;
  r.sparse_dir = (capture / "sparse").string();
  r.out_dir = out.string();
  RunRender(r);
  EvalCommandOptions e;
  e.photos_dir = (capture / "images").string();
  e.renders_dir = out.string();
  e.masks_dir = (capture / "truth/masks").string();
  e.out_json = (out / "report.json").string();
  const nlohmann::json report = RunEval(e);
  return {report["images"]["psnr_mean"].get<double>(),
          report["images"]["coverage_mean"].get<double>()};
}

TEST(Eval, HalfAMeshScoresLowerAndCoversHalf) {
  const fs::path dir = fs::temp_directory_path() / "eval_half_mesh";
  fs::remove_all(dir);
  SynthOptions s;
  s.out_dir = (dir / "capture").string();
  s.calibration_views = 0;
  s.views = 3;
  s.arc_deg = 20;  // near the front: from the side the cut shows the other half from inside
  s.width = 400;
  s.height = 300;
  const SynthSubject subject = MakeBuiltinSubject();
  RunSynth(s, subject);
  const std::string full_path = (dir / "capture/truth/mesh.obj").string();
  const TriangleMesh full = ReadObjFile(full_path);

  // The left half (x below the head's centre, the arc's axis) deleted.
  const double middle = subject.head_center.x();
  TriangleMesh half = full;
  half.faces.clear();
  half.face_texcoords.clear();
  for (size_t f = 0; f < full.faces.size(); ++f) {
    double x = 0;
    for (int k = 0; k < 3; ++k) x += full.vertices[full.faces[f][k]].x() / 3.0;
    if (x < middle) continue;
    half.faces.push_back(full.faces[f]);
    if (!full.face_texcoords.empty()) half.face_texcoords.push_back(full.face_texcoords[f]);
  }
  const std::string half_path = (dir / "half.obj").string();
  WriteObjFile(half, half_path);

  const Scores whole = Measure(dir / "capture", full_path, dir / "renders_full");
  const Scores part = Measure(dir / "capture", half_path, dir / "renders_half");
  std::printf("whole mesh: PSNR %.2f dB, coverage %.3f; left half deleted: PSNR %.2f dB, "
              "coverage %.3f\n",
              whole.psnr, whole.coverage, part.psnr, part.coverage);
  EXPECT_GE(whole.coverage, 0.98);
  EXPECT_GE(whole.psnr, 30.0);
  EXPECT_NEAR(part.coverage, 0.5, 0.15);
  EXPECT_LE(part.psnr, whole.psnr - 10);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace facemvs
