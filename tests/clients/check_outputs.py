"""Reads facemvs's mesh and texture outputs with trimesh, an independent client.

usage: check_outputs.py WORKSPACE
Fails unless face.obj loads with its texture, its per-vertex texture colours agree with the
mesh's own vertex colours (so UVs, image orientation and MTL are read as we meant them),
mesh.ply loads with colours, and face.glb loads as a textured scene.
"""
import sys
from pathlib import Path

import numpy as np
import trimesh


def colour_difference(textured, ply):
    """Per vertex of `textured`: |texture colour - colour of the nearest mesh.ply vertex|."""
    sampled = textured.visual.to_color().vertex_colors[:, :3].astype(float) / 255
    _, nearest = trimesh.proximity.ProximityQuery(ply).vertex(textured.vertices)
    reference = ply.visual.vertex_colors[nearest, :3].astype(float) / 255
    return np.abs(sampled - reference).mean(axis=1)


def main():
    ws = Path(sys.argv[1])
    obj = trimesh.load(ws / "texture/face.obj", process=False, maintain_order=True)
    ply = trimesh.load(ws / "mesh/mesh.ply", process=False)
    assert isinstance(obj, trimesh.Trimesh), type(obj)
    assert obj.visual.kind == "texture", obj.visual.kind
    image = obj.visual.material.image
    assert image is not None, "face.obj: no texture image"
    uv = obj.visual.uv
    assert uv.shape == (len(obj.vertices), 2) and np.all((uv >= 0) & (uv <= 1)), uv.shape
    assert len(obj.faces) == len(ply.faces), (len(obj.faces), len(ply.faces))
    assert ply.visual.kind == "vertex"
    # trimesh splits vertices at UV seams; compare each with the nearest mesh.ply vertex.
    difference = colour_difference(obj, ply)
    print(f"face.obj: {len(obj.faces)} faces, texture {image.size[0]}x{image.size[1]}; "
          f"texture vs vertex colours: median |difference| {np.median(difference):.4f}, "
          f"p90 {np.percentile(difference, 90):.4f}")
    assert np.median(difference) < 0.03, "the texture does not show the mesh's colours"
    scene = trimesh.load(ws / "texture/face.glb")
    geometries = list(scene.geometry.values())
    assert len(geometries) == 1 and geometries[0].visual.kind == "texture"
    assert len(geometries[0].faces) == len(ply.faces)
    glb_image = geometries[0].visual.material.baseColorTexture
    assert glb_image is not None and glb_image.size == image.size
    glb_difference = colour_difference(geometries[0], ply)
    print(f"face.glb: texture vs vertex colours: median |difference| {np.median(glb_difference):.4f}")
    assert np.median(glb_difference) < 0.03, "the glTF texture does not show the mesh's colours"
    print(f"face.glb: {len(geometries[0].faces)} faces, texture {glb_image.size}; mesh.ply: "
          f"{len(ply.vertices)} vertices with colours")


if __name__ == "__main__":
    main()
