"""Minimal glTF 2.0 binary (GLB) writer for coloured triangle meshes (heightfields, module models).

viser's plain meshes take one colour; a GLB carries per-vertex colours, opacity and an unlit material, which
the cost-to-go layers need to show ``V`` in its exact colours from any side.
"""

from __future__ import annotations

import json
import struct

import numpy as np
from numpy.typing import ArrayLike, NDArray

_FLOAT, _UBYTE, _UINT = 5126, 5121, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


def _pad(data: bytes, fill: bytes) -> bytes:
    return data + fill * (-len(data) % 4)


def mesh_glb(
    vertices: ArrayLike,
    faces: ArrayLike,
    colors: ArrayLike,
    *,
    opacity: float = 1.0,
    unlit: bool = False,
    double_sided: bool = True,
) -> bytes:
    """A GLB holding one mesh.

    ``vertices`` is ``(V, 3)`` (cast to float32), ``faces`` ``(F, 3)`` vertex indices, ``colors`` ``(V, 3)`` or
    ``(V, 4)`` uint8 RGB(A) per vertex. ``opacity < 1`` makes the material blend; ``unlit`` shows the colours as
    they are (KHR_materials_unlit), independent of the scene's lights.
    """
    v = np.ascontiguousarray(vertices, dtype=np.float32).reshape(-1, 3)
    f = np.ascontiguousarray(faces, dtype=np.uint32).reshape(-1, 3)
    c = np.ascontiguousarray(colors, dtype=np.uint8)
    if c.ndim != 2 or c.shape[0] != v.shape[0] or c.shape[1] not in (3, 4):
        raise ValueError(f"colors must be (V, 3) or (V, 4) uint8 for V={v.shape[0]} vertices, got {c.shape}")
    if f.size and int(f.max()) >= v.shape[0]:
        raise ValueError("faces refer to a vertex index beyond the vertices")
    if c.shape[1] == 3:
        c = np.concatenate([c, np.full((c.shape[0], 1), 255, np.uint8)], axis=1)
    c = srgb_to_linear_rgba(c)  # glTF vertex colours are linear: sRGB bytes as they are would render washed out
    if not 0.0 < opacity <= 1.0:
        raise ValueError(f"opacity must be in (0, 1], got {opacity}")

    chunks = [v.tobytes(), c.tobytes(), f.tobytes()]
    views, offset = [], 0
    for data, target in zip(chunks, (_ARRAY_BUFFER, _ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER), strict=True):
        views.append({"buffer": 0, "byteOffset": offset, "byteLength": len(data), "target": target})
        offset += len(data) + (-len(data) % 4)
    binary = b"".join(_pad(d, b"\x00") for d in chunks)
    lo = v.min(axis=0).tolist() if v.size else [0.0, 0.0, 0.0]
    hi = v.max(axis=0).tolist() if v.size else [0.0, 0.0, 0.0]
    material: dict[str, object] = {
        "pbrMetallicRoughness": {
            "baseColorFactor": [1.0, 1.0, 1.0, float(opacity)],
            "metallicFactor": 0.0,
            "roughnessFactor": 0.9,
        },
        "doubleSided": double_sided,
        "alphaMode": "BLEND" if opacity < 1.0 else "OPAQUE",
    }
    document: dict[str, object] = {
        "asset": {"version": "2.0", "generator": "harp-mission-control"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "COLOR_0": 1}, "indices": 2, "material": 0}]}],
        "materials": [material],
        "buffers": [{"byteLength": len(binary)}],
        "bufferViews": views,
        "accessors": [
            {"bufferView": 0, "componentType": _FLOAT, "count": int(v.shape[0]), "type": "VEC3", "min": lo, "max": hi},
            {"bufferView": 1, "componentType": _FLOAT, "count": int(c.shape[0]), "type": "VEC4"},
            {"bufferView": 2, "componentType": _UINT, "count": int(f.size), "type": "SCALAR"},
        ],
    }
    if unlit:
        material["extensions"] = {"KHR_materials_unlit": {}}
        document["extensionsUsed"] = ["KHR_materials_unlit"]
    text = _pad(json.dumps(document, separators=(",", ":")).encode(), b" ")
    total = 12 + 8 + len(text) + 8 + len(binary)
    return b"".join(
        [
            struct.pack("<4sII", b"glTF", 2, total),
            struct.pack("<I4s", len(text), b"JSON"),
            text,
            struct.pack("<I4s", len(binary), b"BIN\x00"),
            binary,
        ]
    )


def srgb_to_linear_rgba(rgba: NDArray[np.uint8]) -> NDArray[np.float32]:
    """``(V, 4)`` sRGB bytes to linear float RGBA (the sRGB transfer function; alpha is linear already)."""
    c = rgba.astype(np.float64) / 255.0
    rgb = c[:, :3]
    c[:, :3] = np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)
    return c.astype(np.float32)


def linear_to_srgb_rgba(rgba: NDArray[np.floating]) -> NDArray[np.uint8]:
    """Inverse of :func:`srgb_to_linear_rgba`, rounded to bytes."""
    c = np.clip(np.asarray(rgba, dtype=np.float64), 0.0, 1.0)
    rgb = c[:, :3]
    c[:, :3] = np.where(rgb <= 0.0031308, rgb * 12.92, 1.055 * rgb ** (1 / 2.4) - 0.055)
    return np.rint(c * 255.0).astype(np.uint8)


def read_glb(data: bytes) -> dict[str, np.ndarray]:
    """The ``positions``, ``colors`` (uint8 sRGB RGBA, as given) and ``faces`` of a GLB written by
    :func:`mesh_glb`, and its ``opacity``; used by tests and checks to see exactly what the browser receives."""
    magic, _, total = struct.unpack_from("<4sII", data, 0)
    if magic != b"glTF" or total != len(data):
        raise ValueError("not a GLB")
    json_len, _ = struct.unpack_from("<I4s", data, 12)
    doc = json.loads(data[20 : 20 + json_len])
    bin_start = 20 + json_len + 8
    binary = data[bin_start:]
    dtypes = {_FLOAT: np.float32, _UBYTE: np.uint8, _UINT: np.uint32}
    widths = {"VEC3": 3, "VEC4": 4, "SCALAR": 1}

    def accessor(k: int) -> np.ndarray:
        a = doc["accessors"][k]
        view = doc["bufferViews"][a["bufferView"]]
        raw = binary[view["byteOffset"] : view["byteOffset"] + view["byteLength"]]
        return np.frombuffer(raw, dtype=dtypes[a["componentType"]]).reshape(a["count"], widths[a["type"]])

    prim = doc["meshes"][0]["primitives"][0]
    material = doc["materials"][prim["material"]]
    return {
        "positions": accessor(prim["attributes"]["POSITION"]),
        "colors": linear_to_srgb_rgba(accessor(prim["attributes"]["COLOR_0"])),
        "faces": accessor(prim["indices"]).reshape(-1, 3),
        "opacity": np.float64(material["pbrMetallicRoughness"]["baseColorFactor"][3]),
    }
