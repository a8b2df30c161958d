// Binary glTF 2.0 (.glb) export of a textured mesh: one primitive with positions, normals,
// texture coordinates and 32-bit indices, an unlit material (KHR_materials_unlit: the
// texture holds the photographed shading) and the texture embedded as PNG.
#pragma once

#include <iosfwd>
#include <string>

#include "facemvs/core/mesh.h"

namespace facemvs {

void WriteGlb(const TriangleMesh& mesh, std::ostream& out);
void WriteGlbFile(const TriangleMesh& mesh, const std::string& path);

}  // namespace facemvs
