"""Geometry of the 3-D view: the re-centred scene frame, heightfield meshes, ray picking, route polylines.

Map coordinates are metres in the map frame (see :mod:`planner.grid`: row ``i`` along ``y``, column ``j``
along ``x``). The browser works in float32 (and point clouds default to float16), so the scene is drawn in a
*scene frame* shifted by a whole-metre offset near the map's centre: a map 1000 m from its origin renders as
steadily as one at the origin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.grid import Grid

FloatArray = NDArray[np.float64]

MAX_MESH_SIDE = 240
"""Most heightfield vertices along a side: a 2000 x 2000 map is drawn from its 240 x 240 block summary."""


@dataclass(frozen=True)
class SceneFrame:
    """``scene = map - offset``; ``offset`` is whole metres so the shift itself is exact in float32."""

    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @classmethod
    def around(cls, grid: Grid, ground_z: float) -> SceneFrame:
        x0, x1, y0, y1 = grid.extent
        z = ground_z if math.isfinite(ground_z) else 0.0
        return cls((float(round((x0 + x1) / 2)), float(round((y0 + y1) / 2)), float(round(z))))

    def to_scene(self, xyz: ArrayLike) -> NDArray[np.float32]:
        """Map-frame ``(..., 3)`` metres to scene-frame float32."""
        p = np.asarray(xyz, dtype=np.float64)
        return (p - np.asarray(self.offset)).astype(np.float32)

    def to_map(self, xyz: ArrayLike) -> FloatArray:
        return np.asarray(xyz, dtype=np.float64) + np.asarray(self.offset)


def yaw_wxyz(yaw_deg: float) -> tuple[float, float, float, float]:
    """Quaternion ``(w, x, y, z)`` of a rotation by ``yaw_deg`` about ``+z`` (counter-clockwise from ``+x``)."""
    half = math.radians(yaw_deg) / 2.0
    return (math.cos(half), 0.0, 0.0, math.sin(half))


def block_reduce(values: ArrayLike, stride: int, *, how: str) -> FloatArray:
    """Summary of ``stride x stride`` blocks of a ``(rows, cols)`` array: ``how`` is ``"mean"`` (NaN ignored)
    or ``"min"`` (inf and NaN ignored; a block with no finite value keeps inf, so blocked stays blocked)."""
    a = np.asarray(values, dtype=np.float64)
    if stride <= 1:
        return a.copy()
    rows, cols = a.shape
    pr, pc = -rows % stride, -cols % stride
    padded = np.pad(a, ((0, pr), (0, pc)), constant_values=np.nan)
    blocks = padded.reshape(padded.shape[0] // stride, stride, padded.shape[1] // stride, stride).swapaxes(1, 2)
    blocks = blocks.reshape(*blocks.shape[:2], -1)
    finite = np.isfinite(blocks)
    if how == "mean":
        total = np.where(finite, blocks, 0.0).sum(axis=2)
        count = finite.sum(axis=2)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(count > 0, total / np.maximum(count, 1), np.nan)
    if how == "min":
        return np.where(finite, blocks, np.inf).min(axis=2)
    raise ValueError(f"how must be 'mean' or 'min', got {how!r}")


def mesh_stride(grid: Grid, max_side: int = MAX_MESH_SIDE) -> int:
    return max(1, math.ceil(max(grid.rows, grid.cols) / max_side))


def block_centers(grid: Grid, stride: int) -> tuple[FloatArray, FloatArray]:
    """Map ``(x, y)`` of the centres of the ``stride``-blocks of ``grid`` (each ``(brows, bcols)``)."""
    brows, bcols = math.ceil(grid.rows / stride), math.ceil(grid.cols / stride)
    jc = np.minimum(np.arange(bcols) * stride + (stride - 1) / 2.0, grid.cols - 0.5)
    ic = np.minimum(np.arange(brows) * stride + (stride - 1) / 2.0, grid.rows - 0.5)
    xs = grid.origin_x + (jc + 0.5) * grid.resolution
    ys = grid.origin_y + (ic + 0.5) * grid.resolution
    return np.meshgrid(xs, ys)


def heightfield(
    x: FloatArray, y: FloatArray, z: FloatArray, quads: NDArray[np.bool_] | None = None
) -> tuple[FloatArray, NDArray[np.uint32], NDArray[np.bool_]]:
    """Vertices ``(R*C, 3)`` and triangles of a grid surface through ``(x, y, z)`` (each ``(R, C)``).

    A quad is drawn where ``quads`` (``(R-1, C-1)``) says, by default where its four corners have a finite
    ``z`` (unobserved ground stays a hole). Also returns which vertices are used. Triangles wind
    counter-clockwise seen from ``+z``.
    """
    rows, cols = z.shape
    vertices = np.stack([x.ravel(), y.ravel(), np.nan_to_num(z, nan=0.0).ravel()], axis=1)
    if rows < 2 or cols < 2:
        return vertices, np.zeros((0, 3), np.uint32), np.zeros(rows * cols, bool)
    idx = np.arange(rows * cols).reshape(rows, cols)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    quad = (observed_quads(z) if quads is None else np.asarray(quads, dtype=bool)).ravel()
    faces = np.concatenate([np.stack([a, b, d], 1)[quad], np.stack([a, d, c], 1)[quad]]).astype(np.uint32)
    used = np.zeros(rows * cols, bool)
    used[faces.ravel()] = True
    return vertices, faces, used


def observed_quads(z: FloatArray) -> NDArray[np.bool_]:
    """``(R-1, C-1)``: the quads of a ``(R, C)`` grid surface whose four corners have a finite ``z``."""
    ok = np.isfinite(z)
    return ok[:-1, :-1] & ok[:-1, 1:] & ok[1:, :-1] & ok[1:, 1:]


def fill_nan(z: FloatArray) -> FloatArray:
    """``z`` with NaN replaced by the nearest finite value along each row, then column (a flat fallback)."""
    out = np.array(z, dtype=np.float64)
    finite = np.isfinite(out)
    if not finite.any():
        return np.zeros_like(out)
    if finite.all():
        return out
    from scipy import ndimage

    _, (ii, jj) = ndimage.distance_transform_edt(~finite, return_indices=True)
    return out[ii, jj]


def ray_heightfield(
    origin: ArrayLike, direction: ArrayLike, grid: Grid, elevation: FloatArray, *, fallback_z: float
) -> FloatArray | None:
    """Where a ray (map frame) first meets the terrain ``elevation`` (``(rows, cols)``, NaN unobserved).

    Marches in half-cell steps over the grid, then bisects the crossing to 1 mm. Unobserved cells count as
    ground at ``fallback_z``. Returns the map ``(x, y, z)`` of the hit inside the grid, or ``None``.
    """
    o = np.asarray(origin, dtype=np.float64)
    d = np.asarray(direction, dtype=np.float64)
    norm = float(np.linalg.norm(d))
    if norm == 0.0 or not np.all(np.isfinite(o)) or not np.isfinite(norm):
        return None
    d = d / norm
    x0, x1, y0, y1 = grid.extent
    t_lo, t_hi = 0.0, math.inf
    for axis, (lo, hi) in enumerate(((x0, x1), (y0, y1))):
        if abs(d[axis]) < 1e-12:
            if not lo <= o[axis] <= hi:
                return None
            continue
        ta, tb = sorted(((lo - o[axis]) / d[axis], (hi - o[axis]) / d[axis]))
        t_lo, t_hi = max(t_lo, ta), min(t_hi, tb)
    ground = np.where(np.isfinite(elevation), elevation, fallback_z)
    z_lo, z_hi = float(ground.min()), float(ground.max())
    if d[2] < 0:  # only the stretch of the ray between the highest and the lowest ground can hit it
        t_hi = min(t_hi, (o[2] - z_lo) / -d[2])
        t_lo = max(t_lo, (o[2] - z_hi) / -d[2])
    elif o[2] > z_hi:
        return None
    if not math.isfinite(t_hi) or t_hi < t_lo:
        return None

    def above(t: float) -> float:
        p = o + t * d
        i, j = grid.cell_of(p[0], p[1])
        i = int(np.clip(i, 0, grid.rows - 1))
        j = int(np.clip(j, 0, grid.cols - 1))
        return float(p[2] - ground[i, j])

    step = grid.resolution / 2.0
    t_prev = t_lo
    if above(t_prev) <= 0:
        return o + t_prev * d
    n = math.ceil((t_hi - t_lo) / step) + 1
    for k in range(1, n + 1):
        t = min(t_lo + k * step, t_hi)
        if above(t) <= 0:
            lo, hi = t_prev, t
            while hi - lo > 1e-3:
                mid = (lo + hi) / 2
                lo, hi = (mid, hi) if above(mid) > 0 else (lo, mid)
            p = o + hi * d
            i, j = grid.cell_of(p[0], p[1])
            p[2] = ground[int(np.clip(i, 0, grid.rows - 1)), int(np.clip(j, 0, grid.cols - 1))]
            return p
        t_prev = t
    return None


def polyline_segments(points: ArrayLike) -> NDArray[np.float64]:
    """``(K, 3)`` polyline -> ``(K-1, 2, 3)`` line segments."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if p.shape[0] < 2:
        return np.zeros((0, 2, 3))
    return np.stack([p[:-1], p[1:]], axis=1)


def dashed_segments(points: ArrayLike, dash_m: float = 0.35, gap_m: float = 0.25) -> NDArray[np.float64]:
    """The dashes of a ``(K, 3)`` polyline: ``dash_m`` drawn, ``gap_m`` left out, measured along its length."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if p.shape[0] < 2:
        return np.zeros((0, 2, 3))
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(s[-1])
    if total <= 0:
        return np.zeros((0, 2, 3))
    period = dash_m + gap_m
    starts = np.arange(0.0, total, period)
    ends = np.minimum(starts + dash_m, total)

    def at(t: FloatArray) -> FloatArray:
        return np.stack([np.interp(t, s, p[:, k]) for k in range(3)], axis=1)

    return np.stack([at(starts), at(ends)], axis=1)


def octahedron(radius: float, height: float) -> tuple[FloatArray, NDArray[np.uint32]]:
    """A diamond: square middle of half-width ``radius``, tips ``height`` above and below its centre."""
    v = np.array(
        [[radius, 0, 0], [0, radius, 0], [-radius, 0, 0], [0, -radius, 0], [0, 0, height], [0, 0, -height]],
        dtype=np.float64,
    )
    f = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4], [1, 0, 5], [2, 1, 5], [3, 2, 5], [0, 3, 5]])
    return v, f.astype(np.uint32)


def nice_step(span_m: float, cells: int = 10) -> float:
    """A 1-2-5 step (m) that cuts ``span_m`` into about ``cells`` parts: the grid's cell and the scale bar."""
    if not math.isfinite(span_m) or span_m <= 0:
        return 1.0
    raw = span_m / max(1, cells)
    power = 10.0 ** math.floor(math.log10(raw))
    return next(m * power for m in (1.0, 2.0, 5.0, 10.0) if m * power >= raw)


def scale_bar(x_m: float, y_m: float, z_m: float, length_m: float) -> NDArray[np.float64]:
    """Segments ``(n, 2, 3)`` of a scale bar from ``(x, y)`` east by ``length_m``, with end ticks."""
    tick = 0.08 * length_m
    a, b = np.array([x_m, y_m, z_m]), np.array([x_m + length_m, y_m, z_m])
    up = np.array([0.0, tick, 0.0])
    return np.stack([np.stack([a, b]), np.stack([a - up, a + up]), np.stack([b - up, b + up])])


def north_arrow(x_m: float, y_m: float, z_m: float, length_m: float) -> NDArray[np.float64]:
    """Segments ``(3, 2, 3)`` of an arrow at ``(x, y)`` pointing to ``+y`` (north in an ENU map frame)."""
    base, tip = np.array([x_m, y_m, z_m]), np.array([x_m, y_m + length_m, z_m])
    head = 0.3 * length_m
    left, right = tip + np.array([-0.5 * head, -head, 0.0]), tip + np.array([0.5 * head, -head, 0.0])
    return np.stack([np.stack([base, tip]), np.stack([tip, left]), np.stack([tip, right])])
