"""Geometry of the assembled HARP vehicle and its modules (paper, "Module and Mechanical Design").

Payload-fixed frame ``F_0``: origin at the payload centre, ``x`` forward (the driving direction), ``y`` to
the left, yaw counter-clockwise from the map's ``+x``. Rovers are numbered counter-clockwise from the
front-left: rover 1 front-left, 2 rear-left, 3 rear-right, 4 front-right.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from planner.energy import EnergyParams

_ENERGY = EnergyParams()
FloatArray = NDArray[np.float64]

MODULES: tuple[str, ...] = ("scout", "rover1", "rover2", "rover3", "rover4", "payload")
"""Every module of the team, in telemetry order."""
ROVERS: tuple[str, ...] = ("rover1", "rover2", "rover3", "rover4")
TEAM: tuple[str, ...] = ("payload", *ROVERS)
"""The modules that fly in formation and assemble, in the paper's index order (payload is node 0)."""


def _default_attachment() -> FloatArray:
    # Assembled 1.41 m long x 1.37 m wide with 0.50 x 0.50 m rovers at the corners: the rover centres sit
    # (1.41 - 0.50) / 2 = 0.455 m ahead/behind and (1.37 - 0.50) / 2 = 0.435 m left/right of the centre.
    return np.array([[0.455, 0.435], [-0.455, 0.435], [-0.455, -0.435], [0.455, -0.435]])


@dataclass(frozen=True)
class AssemblyGeometry:
    """Where the rovers attach and how their tracks drive.

    ``attachment_m`` is ``(4, 2)``: ``rho_i = (x_i, y_i)`` of rover ``i`` in ``F_0`` (m).
    """

    attachment_m: FloatArray = field(default_factory=_default_attachment)
    mount_yaw_rad: FloatArray = field(default_factory=lambda: np.zeros(4))
    """Each rover's forward axis relative to ``F_0``'s ``x`` (rad); all tracks run fore-aft by default."""
    track_spacing_m: float = _ENERGY.track_spacing_m
    """Centre-to-centre distance of a rover's two tracks (paper: 0.558 m; default from the energy model)."""
    track_motor_rpm: float = _ENERGY.track_rpm
    """Rated speed of the 90:1 geared track motors (paper: 85 rpm; default from the energy model)."""
    sprocket_radius_m: float = _ENERGY.sprocket_radius_m
    """Drive-sprocket pitch radius (not in the paper; default from the energy model, 0.25 m/s at 85 rpm)."""
    payload_support_height_m: float = _ENERGY.payload_support_height_m
    """Height of the payload's reference point above the ground when assembled (default from the energy
    model: 0.15 m, the assembled height 0.49 m minus the payload's 0.34 m)."""
    lock_capture_radius_m: float = 0.16
    """Largest horizontal misalignment between a payload arm and its rover at which that lock still engages:
    the landing guides' 10 cm (paper) plus 6 cm of passive compliance and axial clearance at the connector."""

    def __post_init__(self) -> None:
        att = np.asarray(self.attachment_m, dtype=np.float64)
        yaw = np.asarray(self.mount_yaw_rad, dtype=np.float64)
        if att.ndim != 2 or att.shape[1] != 2 or att.shape[0] < 1 or not np.all(np.isfinite(att)):
            raise ValueError(f"attachment_m must be a finite (N, 2) array, got shape {att.shape}")
        if yaw.shape != (att.shape[0],) or not np.all(np.isfinite(yaw)):
            raise ValueError(f"mount_yaw_rad must be a finite ({att.shape[0]},) array, got shape {yaw.shape}")
        for name in ("track_spacing_m", "track_motor_rpm", "sprocket_radius_m", "lock_capture_radius_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value}")
        object.__setattr__(self, "attachment_m", att)
        object.__setattr__(self, "mount_yaw_rad", yaw)

    @classmethod
    def from_energy(cls, params: EnergyParams) -> AssemblyGeometry:
        """The default geometry with the track figures of ``params`` (one source for plan and execution)."""
        return cls(
            track_spacing_m=params.track_spacing_m,
            track_motor_rpm=params.track_rpm,
            sprocket_radius_m=params.sprocket_radius_m,
            payload_support_height_m=params.payload_support_height_m,
        )

    @property
    def rovers(self) -> int:
        return int(self.attachment_m.shape[0])

    @property
    def max_track_speed_mps(self) -> float:
        """Track surface speed at the rated motor speed: ``rpm * 2 pi r / 60`` (m/s)."""
        return float(self.track_motor_rpm * 2.0 * np.pi * self.sprocket_radius_m / 60.0)


def rotation(yaw_rad: float) -> FloatArray:
    """``(2, 2)`` rotation by ``yaw_rad`` (counter-clockwise)."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s], [s, c]])


def wrap_angle(angle_rad: float) -> float:
    """An angle wrapped to ``[-pi, pi)`` (rad)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi
