"""Simple models of the modules for the 3-D view (sizes from the paper's "Module and Mechanical Design").

Each model is drawn in the module's own frame (``x`` forward, ``z`` up, origin at the reported position) and
returned as one coloured GLB.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from backend.viewer.glb import mesh_glb

Color = tuple[int, int, int]


@dataclass
class _Parts:
    vertices: list[NDArray[np.float64]] = field(default_factory=list)
    faces: list[NDArray[np.int64]] = field(default_factory=list)
    colors: list[NDArray[np.uint8]] = field(default_factory=list)
    count: int = 0

    def add(self, v: NDArray[np.float64], f: NDArray[np.int64], color: Color) -> None:
        self.vertices.append(v)
        self.faces.append(f + self.count)
        self.colors.append(np.tile(np.asarray(color, np.uint8), (len(v), 1)))
        self.count += len(v)

    def box(
        self, size: tuple[float, float, float], center: tuple[float, float, float], color: Color, yaw_deg: float = 0.0
    ) -> None:
        sx, sy, sz = (s / 2 for s in size)
        corners = np.array([[x, y, z] for z in (-sz, sz) for y in (-sy, sy) for x in (-sx, sx)], dtype=np.float64)
        c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
        corners[:, :2] = corners[:, :2] @ np.array([[c, s], [-s, c]])
        faces = np.array(
            [
                [0, 2, 1],
                [1, 2, 3],
                [4, 5, 6],
                [5, 7, 6],
                [0, 1, 4],
                [1, 5, 4],
                [2, 6, 3],
                [3, 6, 7],
                [0, 4, 2],
                [2, 4, 6],
                [1, 3, 5],
                [3, 7, 5],
            ]
        )
        self.add(corners + np.asarray(center), faces, color)

    def cylinder(
        self, radius: float, height: float, center: tuple[float, float, float], color: Color, n: int = 16
    ) -> None:
        a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
        ring = np.stack([radius * np.cos(a), radius * np.sin(a)], axis=1)
        bottom = np.column_stack([ring, np.full(n, -height / 2)])
        top = np.column_stack([ring, np.full(n, height / 2)])
        v = np.vstack([bottom, top, [[0, 0, -height / 2], [0, 0, height / 2]]]) + np.asarray(center)
        k = np.arange(n)
        k1 = (k + 1) % n
        sides = np.concatenate([np.stack([k, k1, n + k], 1), np.stack([k1, n + k1, n + k], 1)])
        bottom_cap = np.stack([np.full(n, 2 * n), k1, k], 1)
        top_cap = np.stack([np.full(n, 2 * n + 1), n + k, n + k1], 1)
        caps = np.concatenate([bottom_cap, top_cap])
        self.add(v, np.concatenate([sides, caps]), color)

    def glb(self) -> bytes:
        return mesh_glb(np.vstack(self.vertices), np.vstack(self.faces), np.vstack(self.colors))


ROTOR: Color = (40, 40, 44)
TRACK: Color = (30, 30, 30)


def scout_model() -> bytes:
    """The 40 x 40 x 25 cm scout: orange body, Livox LiDAR on top, four rotors."""
    p = _Parts()
    p.box((0.22, 0.22, 0.09), (0, 0, 0.10), (245, 130, 20))
    for yaw in (45.0, -45.0):
        p.box((0.52, 0.035, 0.02), (0, 0, 0.13), (60, 60, 60), yaw_deg=yaw)
    for sx in (-0.18, 0.18):
        for sy in (-0.18, 0.18):
            p.cylinder(0.11, 0.01, (sx, sy, 0.16), ROTOR)
    p.cylinder(0.05, 0.07, (0, 0, 0.19), (20, 20, 20))
    return p.glb()


def rover_model() -> bytes:
    """A 50 x 50 x 24 cm rover: blue frame, two tracks 55.8 cm apart, four rotors."""
    p = _Parts()
    p.box((0.40, 0.42, 0.10), (0, 0, 0.14), (40, 110, 200))
    for side in (-0.279, 0.279):
        p.box((0.245, 0.042, 0.11), (0, side, 0.055), TRACK)
    for sx in (-0.2, 0.2):
        for sy in (-0.2, 0.2):
            p.cylinder(0.10, 0.01, (sx, sy, 0.235), ROTOR)
    p.cylinder(0.012, 0.16, (0, 0, 0.27), (180, 180, 190))  # the payload-support rod
    return p.glb()


def payload_model() -> bytes:
    """The 90 x 90 x 34 cm payload module: green body, X frame, four rotors and the drill below."""
    p = _Parts()
    p.box((0.30, 0.30, 0.14), (0, 0, 0.0), (40, 170, 90))
    for yaw in (45.0, -45.0):
        p.box((1.20, 0.05, 0.03), (0, 0, 0.06), (60, 60, 60), yaw_deg=yaw)
    tip = 0.60 / math.sqrt(2.0)  # arm tips on the diagonals
    for sx in (-tip, tip):
        for sy in (-tip, tip):
            p.cylinder(0.14, 0.012, (sx, sy, 0.09), ROTOR)
    p.cylinder(0.025, 0.22, (0, 0, -0.18), (200, 200, 205))
    return p.glb()


def model_for(module: str) -> bytes:
    if module == "scout":
        return scout_model()
    if module == "payload":
        return payload_model()
    if module.startswith("rover"):
        return rover_model()
    raise ValueError(f"no model for module {module!r}")


PAYLOAD_LOCKS_M: tuple[tuple[float, float], ...] = ((0.455, 0.435), (-0.455, 0.435), (-0.455, -0.435), (0.455, -0.435))
"""Where the payload's four locks meet rovers 1..4 in its frame (fleet.geometry's attachment points)."""
