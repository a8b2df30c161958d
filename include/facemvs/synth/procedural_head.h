// A built-in head that needs no files: an ellipsoid displaced by nose, brow ridge, eye
// sockets, lips and chin, with a procedural skin texture strong enough for stereo matching.
// +Y is up, the face looks towards +Z, units are metres; the head centre is the origin.
#pragma once

#include "facemvs/core/mesh.h"

namespace facemvs {

struct ProceduralHeadOptions {
  int rows = 256;           // latitude steps
  int columns = 512;        // longitude steps
  int texture_size = 2048;  // square texture
  uint32_t seed = 7;
  void Check() const;
};

TriangleMesh MakeProceduralHead(const ProceduralHeadOptions& options = ProceduralHeadOptions());

}  // namespace facemvs
