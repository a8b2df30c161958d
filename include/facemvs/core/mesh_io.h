// OBJ (+MTL and diffuse texture) and PLY (ASCII and binary little-endian) reading and writing.
// Our own small readers: see third_party_notes/README.md for why.
#pragma once

#include <iosfwd>
#include <string>

#include "facemvs/core/mesh.h"

namespace facemvs {

// Reads OBJ geometry from a stream; `source` names it in errors. Polygons are fanned into
// triangles. Returns the name of the MTL library (mtllib) in *mtllib, if any.
TriangleMesh ReadObj(std::istream& in, const std::string& source, std::string* mtllib);
// Reads an OBJ file with its MTL and diffuse texture (map_Kd) when referenced.
TriangleMesh ReadObjFile(const std::string& path);
// Writes path (.obj) with NAME.mtl and the texture (mesh.texture_name or NAME.png) beside it.
void WriteObjFile(const TriangleMesh& mesh, const std::string& path);

TriangleMesh ReadPly(std::istream& in, const std::string& source);
TriangleMesh ReadPlyFile(const std::string& path);
void WritePly(const TriangleMesh& mesh, std::ostream& out, bool binary = true);
void WritePlyFile(const TriangleMesh& mesh, const std::string& path, bool binary = true);

// By extension: .obj or .ply.
TriangleMesh ReadMeshFile(const std::string& path);
void WriteMeshFile(const TriangleMesh& mesh, const std::string& path);

}  // namespace facemvs
