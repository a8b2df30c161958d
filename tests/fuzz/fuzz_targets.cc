// libFuzzer targets for every reader of outside files. Each feeds the bytes to one reader;
// facemvs::Error is the expected answer to bad input, anything else (a crash, another
// exception, a sanitizer report) is a bug. Compiled once for every target: fuzz_entry.cc names
// the reader.
#include "fuzz_targets.h"

#include <cstddef>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "facemvs/core/dense_io.h"
#include "facemvs/core/error.h"
#include "facemvs/core/exif.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/mesh_io.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/core/transforms_io.h"

namespace facemvs {
namespace {

std::istringstream Stream(const std::string& bytes) {
  std::istringstream in(bytes);
  in.imbue(std::locale::classic());
  return in;
}

}  // namespace

void FeedFuzzInput(const std::string& target, const std::string& bytes) {
  if (target == "colmap_text") {
    SparseModel model;
    auto cameras = Stream(bytes);
    ReadCamerasText(cameras, &model, "cameras.txt");
    auto images = Stream(bytes);
    ReadImagesText(images, &model, "images.txt");
    auto points = Stream(bytes);
    ReadPoints3DText(points, &model, "points3D.txt");
  } else if (target == "colmap_binary") {
    SparseModel model;
    auto cameras = Stream(bytes);
    ReadCamerasBinary(cameras, &model, "cameras.bin");
    auto images = Stream(bytes);
    ReadImagesBinary(images, &model, "images.bin");
    auto points = Stream(bytes);
    ReadPoints3DBinary(points, &model, "points3D.bin");
  } else if (target == "transforms") {
    const nlohmann::json j = nlohmann::json::parse(bytes, nullptr, /*allow_exceptions=*/false);
    if (!j.is_discarded()) TransformsToModel(j, "transforms.json");
  } else if (target == "ply") {
    auto in = Stream(bytes);
    ReadPly(in, "fuzz.ply").Check();
  } else if (target == "obj") {
    auto in = Stream(bytes);
    std::string mtllib;
    ReadObj(in, "fuzz.obj", &mtllib).Check();
  } else if (target == "image") {
    DecodeImage(bytes, "fuzz image");
  } else if (target == "exif") {
    ParseExifFocal(std::vector<uint8_t>(bytes.begin(), bytes.end()));
  } else if (target == "dense") {
    auto in = Stream(bytes);
    ReadDenseMap(in, "fuzz.bin");
  } else {
    throw std::logic_error("unknown fuzz target " + target);
  }
}

}  // namespace facemvs
