"""Colour scales of the 3-D view (paper, Fig. 4): elevation for the scout's cloud and the terrain, cost-to-go
``V`` from yellow (low) to blue-purple (high) with infeasible states in gray, one colour per route.

Every function takes float arrays and returns ``uint8`` RGB arrays of shape ``(..., 3)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

U8 = NDArray[np.uint8]

# Anchors of matplotlib's viridis (purple -> blue -> green -> yellow) at 0, 1/8, ..., 1.
_VIRIDIS = np.array(
    [
        (68, 1, 84), (71, 44, 122), (59, 81, 139), (44, 113, 142), (33, 145, 140),
        (39, 173, 129), (92, 200, 99), (170, 220, 50), (253, 231, 37),
    ],
    dtype=np.float64,
)  # fmt: skip
# Anchors of Google's turbo (dark blue -> cyan -> green -> yellow -> red), the usual LiDAR height scale.
_TURBO = np.array(
    [
        (48, 18, 59), (70, 107, 227), (41, 187, 236), (49, 242, 153), (162, 252, 60),
        (237, 208, 58), (251, 128, 34), (208, 47, 5), (122, 4, 3),
    ],
    dtype=np.float64,
)  # fmt: skip

INFEASIBLE_GRAY: tuple[int, int, int] = (150, 150, 150)
"""Blocked states of a cost-to-go layer (paper, Fig. 4: "blocked states shown in gray")."""
ROUTE_COLORS: tuple[tuple[int, int, int], ...] = (
    (230, 30, 30),  # red: start 1 (the paper's)
    (0, 255, 255),  # cyan: start 2 (the paper's)
    (255, 140, 0),  # orange: start 3 (the paper's yellow would vanish on the low end of the cost-to-go)
    (230, 60, 230),  # magenta, blue and pink for further starts
    (0, 80, 255),
    (255, 120, 170),
)
"""One colour per start, each far (CIE76 distance at least 35) from every colour of the cost-to-go scale, the
infeasible gray and the terrain's tones, so a route stays visible on any layer."""
GOAL_WHITE: tuple[int, int, int] = (255, 255, 255)
HIGHLIGHT: tuple[int, int, int] = (255, 255, 255)
TERRAIN_LOW: tuple[int, int, int] = (96, 88, 78)
TERRAIN_HIGH: tuple[int, int, int] = (205, 196, 178)
OBSTACLE_TINT: tuple[int, int, int] = (135, 62, 48)
UNOBSERVED: tuple[int, int, int] = (52, 58, 72)
REPLAN_GREEN: tuple[int, int, int] = (0, 255, 0)
SURVEY_CYAN: tuple[int, int, int] = (0, 220, 255)
"""A survey's lines: apart from the routes' colours, the re-plan's green and the elevation ramp's ends."""
"""A mission's route re-planned in flight: far from every layer and route colour (CIE76, tested)."""
"""Ground the scan did not see: dark slate, unlike any earth tone or cost-to-go colour."""


def _ramp(anchors: NDArray[np.float64], t: NDArray[np.float64]) -> U8:
    """Piecewise-linear colour ramp over evenly spaced ``anchors`` at ``t`` in ``[0, 1]``."""
    t = np.clip(np.nan_to_num(t, nan=0.0), 0.0, 1.0)
    pos = t * (len(anchors) - 1)
    k = np.minimum(pos.astype(np.int64), len(anchors) - 2)
    f = (pos - k)[..., None]
    rgb = anchors[k] * (1.0 - f) + anchors[k + 1] * f
    return np.rint(rgb).astype(np.uint8)


def normalize(values: ArrayLike, low: float | None = None, high: float | None = None) -> NDArray[np.float64]:
    """``values`` mapped to ``[0, 1]`` between ``low`` and ``high`` (default: finite min and max); NaN stays NaN."""
    v = np.asarray(values, dtype=np.float64)
    finite = v[np.isfinite(v)]
    if low is None:
        low = float(finite.min()) if finite.size else 0.0
    if high is None:
        high = float(finite.max()) if finite.size else 1.0
    span = high - low if high > low else 1.0
    out = (v - low) / span
    out[~np.isfinite(v)] = np.nan
    return out


def elevation_colors(z: ArrayLike) -> U8:
    """Turbo colours of heights ``z`` (m), stretched between their 2nd and 98th percentiles."""
    z = np.asarray(z, dtype=np.float64)
    finite = z[np.isfinite(z)]
    if finite.size == 0:
        return np.full((*z.shape, 3), INFEASIBLE_GRAY, dtype=np.uint8)
    low, high = (float(q) for q in np.percentile(finite, [2.0, 98.0]))
    return _ramp(_TURBO, normalize(z, low, high))


def terrain_colors(z: ArrayLike, obstacle: ArrayLike | None = None) -> U8:
    """Earth tones of the terrain surface from low to high ground; obstacle cells tinted red-brown."""
    t = np.clip(np.nan_to_num(normalize(z), nan=0.0), 0.0, 1.0)[..., None]
    rgb = np.asarray(TERRAIN_LOW, np.float64) * (1 - t) + np.asarray(TERRAIN_HIGH, np.float64) * t
    if obstacle is not None:
        o = np.asarray(obstacle, dtype=bool)
        rgb[o] = 0.35 * rgb[o] + 0.65 * np.asarray(OBSTACLE_TINT, np.float64)
    return np.rint(rgb).astype(np.uint8)


def cost_to_go_colors(values: ArrayLike, high: float | None = None) -> U8:
    """Colours of cost-to-go ``V`` (Wh): yellow at 0, blue-purple at ``high`` (default: the finite maximum),
    :data:`INFEASIBLE_GRAY` where ``V`` is inf or NaN (no route to the goal from that state)."""
    v = np.asarray(values, dtype=np.float64)
    feasible = np.isfinite(v)
    rgb = _ramp(_VIRIDIS, 1.0 - normalize(v, 0.0, high))
    rgb[~feasible] = INFEASIBLE_GRAY
    return rgb


def route_color(index: int) -> tuple[int, int, int]:
    """The colour of start ``index`` (0-based): red, cyan, orange for the first three (the paper: red, cyan,
    yellow; yellow is the low end of the cost-to-go)."""
    return ROUTE_COLORS[index % len(ROUTE_COLORS)]


def hex_color(rgb: tuple[int, int, int] | NDArray[np.uint8]) -> str:
    """``#rrggbb`` of an RGB triple."""
    r, g, b = (int(v) for v in rgb)
    return f"#{r:02x}{g:02x}{b:02x}"


def palette() -> dict[str, object]:
    """The view's colours for the page (``GET /viewer/palette``), so the page draws routes and legends in the
    colours the 3-D view uses: routes by start, cost-to-go stops from V = 0 to the layer's maximum, the
    infeasible gray, elevation stops from low to high, the goal."""
    return {
        "routes": [hex_color(c) for c in ROUTE_COLORS],
        "cost_to_go": [hex_color(c) for c in cost_to_go_colors(np.linspace(0.0, 1.0, 9))],
        "infeasible": hex_color(INFEASIBLE_GRAY),
        "elevation": [hex_color(c) for c in _TURBO.astype(np.uint8)],
        "goal": hex_color(GOAL_WHITE),
    }
