"""Tiny mesh files written by tests: a textured OBJ quad, a hand-made glTF card
(JSON, buffers and image as data URIs, or a separate buffer file), PLY
triangles with or without normals."""

from __future__ import annotations

import base64
import io
import json
from pathlib import Path

import numpy as np

#: A quad of side 2 at z = 0 facing +Z, and the same corners' UVs in OBJ's
#: convention (v up) and glTF's (v down).
QUAD = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float32)
QUAD_UV_OBJ = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)
QUAD_UV_GLTF = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], np.float32)


def quadrant_texture(size: int = 8) -> np.ndarray:
    """(size, size, 3) uint8, image rows top-down: red top-left, green top-right,
    blue bottom-left, white bottom-right."""
    half = size // 2
    image = np.zeros((size, size, 3), np.uint8)
    image[:half, :half] = (255, 0, 0)
    image[:half, half:] = (0, 255, 0)
    image[half:, :half] = (0, 0, 255)
    image[half:, half:] = (255, 255, 255)
    return image


def png_bytes(image: np.ndarray) -> bytes:
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(np.asarray(image, np.uint8)).save(buffer, format="PNG")
    return buffer.getvalue()


def write_textured_obj(folder: Path, *, texture: np.ndarray | None = None, texture_name: str = "quadrants.png",
                       kd=(0.5, 0.5, 0.5)) -> Path:
    """quad.obj + quad.mtl (``map_Kd texture_name``); the PNG only if ``texture`` is given."""
    folder = Path(folder)
    lines = ["mtllib quad.mtl"] + [f"v {x} {y} {z}" for x, y, z in QUAD] + \
            [f"vt {u} {v}" for u, v in QUAD_UV_OBJ] + ["vn 0 0 1", "usemtl card", "f 1/1/1 2/2/1 3/3/1 4/4/1"]
    (folder / "quad.obj").write_text("\n".join(lines) + "\n")
    (folder / "quad.mtl").write_text(f"newmtl card\nKd {kd[0]} {kd[1]} {kd[2]}\nmap_Kd {texture_name}\n")
    if texture is not None:
        (folder / texture_name).write_bytes(png_bytes(texture))
    return folder / "quad.obj"


def write_gltf(path: Path, *, texture: np.ndarray | None = None, factor=(1.0, 1.0, 1.0, 1.0), normals=None,
               positions=QUAD, texcoords=QUAD_UV_GLTF, separate_buffer: bool = False) -> Path:
    """A one-node glTF 2.0 file ("card") of a quad (two triangles), written by
    hand so that the file follows the specification, not trimesh's exporter."""
    path = Path(path)
    positions = np.asarray(positions, np.float32)
    indices = np.array([0, 1, 2, 0, 2, 3], np.uint16)
    blobs = [indices.tobytes() + b"\0\0", positions.tobytes(), np.asarray(texcoords, np.float32).tobytes()]
    accessors = [{"bufferView": 0, "componentType": 5123, "count": 6, "type": "SCALAR"},
                 {"bufferView": 1, "componentType": 5126, "count": len(positions), "type": "VEC3",
                  "min": positions.min(axis=0).tolist(), "max": positions.max(axis=0).tolist()},
                 {"bufferView": 2, "componentType": 5126, "count": len(positions), "type": "VEC2"}]
    attributes = {"POSITION": 1, "TEXCOORD_0": 2}
    if normals is not None:
        blobs.append(np.asarray(normals, np.float32).tobytes())
        accessors.append({"bufferView": 3, "componentType": 5126, "count": len(positions), "type": "VEC3"})
        attributes["NORMAL"] = 3
    offsets = np.cumsum([0] + [len(b) for b in blobs])
    data = b"".join(blobs)
    uri = (path.stem + ".bin") if separate_buffer else \
        "data:application/octet-stream;base64," + base64.b64encode(data).decode("ascii")
    pbr = {"baseColorFactor": list(factor), "metallicFactor": 0.0, "roughnessFactor": 1.0}
    document = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
                "nodes": [{"mesh": 0, "name": "card"}],
                "meshes": [{"primitives": [{"attributes": attributes, "indices": 0, "material": 0}]}],
                "materials": [{"pbrMetallicRoughness": pbr}],
                "buffers": [{"byteLength": len(data), "uri": uri}],
                "bufferViews": [{"buffer": 0, "byteOffset": int(offsets[i]), "byteLength": len(b)}
                                for i, b in enumerate(blobs)],
                "accessors": accessors}
    if texture is not None:
        pbr["baseColorTexture"] = {"index": 0}
        document["textures"] = [{"source": 0}]
        document["images"] = [{"uri": "data:image/png;base64," + base64.b64encode(png_bytes(texture)).decode()}]
    path.write_text(json.dumps(document))
    if separate_buffer:
        (path.parent / uri).write_bytes(data)
    return path


def ply_text(vertices, faces, normals=None) -> str:
    """An ASCII PLY of triangles, with ``nx ny nz`` per vertex where ``normals`` is given."""
    header = ["ply", "format ascii 1.0", f"element vertex {len(vertices)}",
              "property float x", "property float y", "property float z"]
    if normals is not None:
        header += ["property float nx", "property float ny", "property float nz"]
    header += [f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header"]
    rows = [" ".join(f"{v:.6g}" for v in (list(p) + (list(normals[i]) if normals is not None else [])))
            for i, p in enumerate(vertices)]
    rows += ["3 " + " ".join(str(int(k)) for k in face) for face in faces]
    return "\n".join(header + rows) + "\n"
