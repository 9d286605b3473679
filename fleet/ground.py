"""Coordinated ground motion of the assembled vehicle (paper, "Coordinated Ground Motion").

The payload and four rovers move as one planar rigid body. A payload twist ``xi = (v_x, v_y, w)`` in the
payload frame ``F_0`` (m/s, m/s, rad/s) gives rover ``i`` the velocity ``v_i = v_0 + w J rho_i`` with
``J = [[0, -1], [1, 0]]`` (Eq. rigid-body-rover-velocity). Each rover, a skid-steered tracked vehicle,
turns that into left and right track speeds ``u_fwd -/+ w s / 2`` (``s`` the track spacing, ``u_fwd`` the
component of ``v_i`` along the rover's forward axis); the lateral component is taken up by track slip, as
in any skid-steered vehicle. When a track would exceed the motors' rated speed the *whole twist* is scaled
down by one factor, so every track speed keeps its ratio to the others and the motion stays rigid (the
same instantaneous centre of rotation).

:class:`PathFollower` is the assembled vehicle's path-following controller (pure pursuit with
turn-in-place for large heading errors); it outputs a twist for :func:`allocate_tracks`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fleet.commands import DriveAssembled
from fleet.geometry import AssemblyGeometry
from planner.energy import EnergyParams
from planner.manoeuvres import DriveParams

FloatArray = NDArray[np.float64]

J = np.array([[0.0, -1.0], [1.0, 0.0]])
"""The planar skew-symmetric matrix of the paper."""


def rigid_body_velocities(twist: ArrayLike, attachment_m: ArrayLike) -> FloatArray:
    """Rover velocities ``v_i = v_0 + w J rho_i`` (``(N, 2)``, m/s, in ``F_0``).

    ``twist`` is ``(v_x, v_y, w)`` (m/s, m/s, rad/s) of the payload in ``F_0``; ``attachment_m`` is
    ``(N, 2)`` (m), rover ``i``'s ``rho_i``.
    """
    vx, vy, w = (float(c) for c in np.asarray(twist, dtype=np.float64))
    rho = np.asarray(attachment_m, dtype=np.float64)
    return np.array([vx, vy]) + w * (rho @ J.T)


def track_speeds(
    rover_velocities: ArrayLike, yaw_rate: float, *, track_spacing_m: float, mount_yaw_rad: ArrayLike
) -> FloatArray:
    """Left and right track speeds ``(N, 2)`` (m/s): ``u_fwd - w s/2`` and ``u_fwd + w s/2``.

    ``rover_velocities`` is ``(N, 2)`` in ``F_0`` (m/s); ``u_fwd`` is its component along each rover's
    forward axis, which is turned ``mount_yaw_rad`` (``(N,)``) from ``F_0``'s ``x``.
    """
    v = np.asarray(rover_velocities, dtype=np.float64)
    m = np.asarray(mount_yaw_rad, dtype=np.float64)
    forward = np.cos(m) * v[:, 0] + np.sin(m) * v[:, 1]
    half = 0.5 * yaw_rate * track_spacing_m
    return np.column_stack([forward - half, forward + half])


@dataclass(frozen=True)
class TrackAllocation:
    """Result of :func:`allocate_tracks`: the twist actually applied and each rover's command."""

    requested_twist: FloatArray
    """``(3,)`` twist asked for, ``(v_x, v_y, w)`` in ``F_0``."""
    twist: FloatArray
    """``(3,)`` twist applied: ``scale * requested_twist``."""
    scale: float
    """Common factor in ``(0, 1]`` that keeps every track within its rated speed (1 when none saturates)."""
    rover_velocities: FloatArray
    """``(N, 2)`` rover velocities for ``twist`` (m/s, ``F_0``)."""
    track_speeds: FloatArray
    """``(N, 2)`` left/right track speeds (m/s), all within ``[-max, max]``."""


def allocate_tracks(twist: ArrayLike, geometry: AssemblyGeometry) -> TrackAllocation:
    """Rigid-body allocation of a payload twist to the rovers' tracks, saturated by one common scale."""
    requested = np.asarray(twist, dtype=np.float64).reshape(3)
    if not np.all(np.isfinite(requested)):
        raise ValueError(f"twist must be finite, got {requested.tolist()}")
    v = rigid_body_velocities(requested, geometry.attachment_m)
    tracks = track_speeds(
        v, requested[2], track_spacing_m=geometry.track_spacing_m, mount_yaw_rad=geometry.mount_yaw_rad
    )
    peak = float(np.abs(tracks).max())
    limit = geometry.max_track_speed_mps
    scale = 1.0 if peak <= limit else limit / peak
    if scale == 1.0:
        return TrackAllocation(requested, requested.copy(), 1.0, v, tracks)
    return TrackAllocation(requested, requested * scale, scale, v * scale, tracks * scale)


def twist_from_track_speeds(tracks: ArrayLike, geometry: AssemblyGeometry) -> FloatArray:
    """The rigid-body twist ``(v_x, v_y, w)`` that best explains measured track speeds ``(N, 2)``.

    Least squares over every rover's forward speed ``(l + r) / 2`` and yaw rate ``(r - l) / s``. With all
    tracks parallel the lateral velocity is unobservable and comes out 0 (minimum-norm solution).
    """
    t = np.asarray(tracks, dtype=np.float64)
    rho = geometry.attachment_m
    c, s = np.cos(geometry.mount_yaw_rad), np.sin(geometry.mount_yaw_rad)
    n = rho.shape[0]
    # forward_i = c_i (v_x - w y_i) + s_i (v_y + w x_i); yaw_i = w
    rows_fwd = np.column_stack([c, s, -c * rho[:, 1] + s * rho[:, 0]])
    rows_yaw = np.column_stack([np.zeros(n), np.zeros(n), np.ones(n)])
    a = np.vstack([rows_fwd, rows_yaw])
    b = np.concatenate([0.5 * (t[:, 0] + t[:, 1]), (t[:, 1] - t[:, 0]) / geometry.track_spacing_m])
    solution, *_ = np.linalg.lstsq(a, b, rcond=None)
    return solution


@dataclass
class PathFollower:
    """Pure-pursuit path following for the assembled vehicle on a polyline ``path_xy`` (``(K, 2)``, m).

    Each call to :meth:`command` takes the vehicle pose (m, m, rad) and returns a twist ``(v, 0, w)`` in the
    payload frame. The projection onto the path only moves forward, so the vehicle never turns back to a
    part it has passed. Near the end the speed falls linearly to ``min_speed_mps`` over ``slow_radius_m``;
    the path is finished within ``goal_tolerance_m`` of its last point.
    """

    path_xy: FloatArray
    speed_mps: float = 0.2
    lookahead_m: float = 0.4
    goal_tolerance_m: float = 0.05
    slow_radius_m: float = 0.3
    min_speed_mps: float = 0.03
    max_yaw_rate_rps: float = 0.6
    turn_in_place_rad: float = math.radians(50.0)
    """Heading errors above this rotate the vehicle in place before driving on."""
    heading_gain: float = 1.5
    """Yaw-rate gain (1/s) while turning in place."""
    progress_m: float = field(default=0.0, init=False)
    _s: FloatArray = field(init=False, repr=False)
    _seg: int = field(default=0, init=False, repr=False)

    def __post_init__(self) -> None:
        p = np.asarray(self.path_xy, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 1 or not np.all(np.isfinite(p)):
            raise ValueError(f"path_xy must be a finite (K, 2) array with K >= 1, got shape {p.shape}")
        keep = np.concatenate([[True], np.hypot(*np.diff(p, axis=0).T) > 1e-9])
        p = p[keep]
        if p.shape[0] == 1:
            p = np.vstack([p, p])
        for name in ("speed_mps", "lookahead_m", "goal_tolerance_m", "max_yaw_rate_rps"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value}")
        self.path_xy = p
        self._s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])

    @property
    def length_m(self) -> float:
        return float(self._s[-1])

    @property
    def fraction(self) -> float:
        """Share of the path's length covered so far, in ``[0, 1]``."""
        return 1.0 if self.length_m <= 0 else min(1.0, self.progress_m / self.length_m)

    def _project(self, x: float, y: float) -> None:
        """Advance ``progress_m`` to the closest point ahead within a window of the lookahead."""
        p, s = self.path_xy, self._s
        best_d2, best_s, best_seg = math.inf, self.progress_m, self._seg
        k = self._seg
        while k < p.shape[0] - 1 and s[k] <= self.progress_m + 2.0 * self.lookahead_m:
            ax, ay = p[k]
            dx, dy = p[k + 1, 0] - ax, p[k + 1, 1] - ay
            seg_len2 = dx * dx + dy * dy
            t = 0.0 if seg_len2 == 0 else max(0.0, min(1.0, ((x - ax) * dx + (y - ay) * dy) / seg_len2))
            cx, cy = ax + t * dx, ay + t * dy
            d2 = (x - cx) ** 2 + (y - cy) ** 2
            cand = s[k] + t * math.sqrt(seg_len2)
            if d2 < best_d2 and cand >= self.progress_m - 1e-9:
                best_d2, best_s, best_seg = d2, cand, k
            k += 1
        self.progress_m, self._seg = max(self.progress_m, best_s), best_seg

    def point_at(self, s_m: float) -> tuple[float, float]:
        """The path point at arc length ``s_m`` (clamped to the path)."""
        s = min(max(s_m, 0.0), self.length_m)
        k = int(min(np.searchsorted(self._s, s, side="right") - 1, self.path_xy.shape[0] - 2))
        seg = self._s[k + 1] - self._s[k]
        t = 0.0 if seg <= 0 else (s - self._s[k]) / seg
        a, b = self.path_xy[k], self.path_xy[k + 1]
        return float(a[0] + t * (b[0] - a[0])), float(a[1] + t * (b[1] - a[1]))

    def distance_to_end(self, x: float, y: float) -> float:
        end = self.path_xy[-1]
        return math.hypot(float(end[0]) - x, float(end[1]) - y)

    def done(self, x: float, y: float) -> bool:
        return (
            self.progress_m >= self.length_m - self.lookahead_m and self.distance_to_end(x, y) <= self.goal_tolerance_m
        )

    def command(self, x: float, y: float, yaw_rad: float) -> FloatArray:
        """Twist ``(v, 0, w)`` (m/s, m/s, rad/s) in the payload frame; zeros once the path is finished."""
        self._project(x, y)
        if self.done(x, y):
            return np.zeros(3)
        to_end = self.distance_to_end(x, y)
        remaining = max(self.length_m - self.progress_m, to_end)
        tx, ty = self.point_at(self.progress_m + self.lookahead_m)
        if remaining <= self.lookahead_m:
            tx, ty = (float(c) for c in self.path_xy[-1])
        dx, dy = tx - x, ty - y
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        fx, fy = c * dx + s * dy, -s * dx + c * dy  # target in the vehicle frame
        dist = math.hypot(fx, fy)
        heading_error = math.atan2(fy, fx) if dist > 1e-9 else 0.0
        if abs(heading_error) > self.turn_in_place_rad:
            w = max(-self.max_yaw_rate_rps, min(self.max_yaw_rate_rps, self.heading_gain * heading_error))
            return np.array([0.0, 0.0, w])
        v = self.speed_mps
        if remaining < self.slow_radius_m:
            v = max(self.min_speed_mps, self.speed_mps * remaining / self.slow_radius_m)
        curvature = 2.0 * fy / (dist * dist) if dist > 1e-9 else 0.0
        w = max(-self.max_yaw_rate_rps, min(self.max_yaw_rate_rps, v * curvature))
        return np.array([v, 0.0, w])


def path_follower(command: DriveAssembled, drive: DriveParams, energy: EnergyParams) -> PathFollower:
    """The follower of a drive command, with the plan's figures (the command's own speed, if it sets one)."""
    return PathFollower(
        command.path[:, :2],
        speed_mps=command.speed_mps or drive.speed_m_s(energy),
        lookahead_m=drive.lookahead_m,
        goal_tolerance_m=drive.goal_tolerance_m,
        slow_radius_m=drive.slow_radius_m,
    )
