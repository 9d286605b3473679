"""Compiled inner loops of the simulated team (numba): RTK estimates, wind, and multirotor dynamics.

Arrays are ``(n, 3)`` per module (m, m/s, m/s^2) and ``(n,)`` for yaw (rad); every function updates its
arguments in place. They are plain loops over a handful of modules, compiled once and cached on disk.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

NORMALS_PER_STEP_PER_MODULE = 13
"""Standard normals one module uses per step: bias 3, position noise 3, velocity noise 3, local wind 3, yaw 1."""
NORMALS_PER_STEP_SHARED = 6
"""Standard normals shared by the team per step: gust 3, track slip 3."""


@numba.njit(cache=True)
def sense_step(
    pos: FloatArray,
    vel: FloatArray,
    yaw: FloatArray,
    bias: FloatArray,
    local: FloatArray,
    gust: FloatArray,
    normals: FloatArray,
    bias_decay: float,
    bias_kick: FloatArray,
    white_sigma: FloatArray,
    velocity_sigma: float,
    yaw_sigma: float,
    local_decay: float,
    local_kick: FloatArray,
    gust_decay: float,
    gust_kick: FloatArray,
    est_pos: FloatArray,
    est_vel: FloatArray,
    est_yaw: FloatArray,
) -> None:
    """Advance the bias and wind processes (Ornstein-Uhlenbeck) and write this step's estimates.

    ``normals`` holds ``13 n + 6`` standard normals (see the constants above); the last three are unused
    here (track slip).
    """
    n = pos.shape[0]
    k = 0
    for i in range(n):
        for a in range(3):
            bias[i, a] = bias[i, a] * bias_decay + normals[k] * bias_kick[a]
            est_pos[i, a] = pos[i, a] + bias[i, a] + normals[k + 1] * white_sigma[a]
            est_vel[i, a] = vel[i, a] + normals[k + 2] * velocity_sigma
            local[i, a] = local[i, a] * local_decay + normals[k + 3] * local_kick[a]
            k += 4
        est_yaw[i] = yaw[i] + normals[k] * yaw_sigma
        k += 1
    for a in range(3):
        gust[a] = gust[a] * gust_decay + normals[k + a] * gust_kick[a]


@numba.njit(cache=True)
def flight_step(
    pos: FloatArray,
    vel: FloatArray,
    acc: FloatArray,
    yaw: FloatArray,
    dist_hat: FloatArray,
    u: FloatArray,
    yaw_ref: FloatArray,
    wind_mean: FloatArray,
    gust: FloatArray,
    local: FloatArray,
    flying: BoolArray,
    landing: BoolArray,
    floor: FloatArray,
    dt: float,
    actuator_tau: float,
    disturbance_tau: float,
    drag: float,
    max_xy: float,
    max_z: float,
    yaw_gain: float,
    max_yaw_rate: float,
    touched: BoolArray,
) -> None:
    """One step of every flying module; ``touched[i]`` is set when module ``i`` reached its landing floor.

    Commanded acceleration ``u`` minus the autopilot's disturbance estimate, saturated (horizontal norm,
    vertical value), goes through a first-order lag; drag ``drag * (wind - v)`` acts on the module; the
    disturbance estimate low-passes the drag with ``disturbance_tau``. Yaw follows a rate-limited
    proportional law toward ``yaw_ref``.
    """
    n = pos.shape[0]
    lag = dt / actuator_tau
    obs = dt / disturbance_tau
    for i in range(n):
        touched[i] = False
        if not flying[i]:
            continue
        d = np.empty(3)
        c = np.empty(3)
        for a in range(3):
            d[a] = drag * (wind_mean[a] + gust[a] + local[i, a] - vel[i, a])
            dist_hat[i, a] += (d[a] - dist_hat[i, a]) * obs
            c[a] = u[i, a] - dist_hat[i, a]
        h = math.hypot(c[0], c[1])
        if h > max_xy:
            c[0] *= max_xy / h
            c[1] *= max_xy / h
        c[2] = min(max_z, max(-max_z, c[2]))
        for a in range(3):
            acc[i, a] += (c[a] - acc[i, a]) * lag
            vel[i, a] += (acc[i, a] + d[a]) * dt
            pos[i, a] += vel[i, a] * dt
        err = (yaw_ref[i] - yaw[i] + math.pi) % (2.0 * math.pi) - math.pi
        rate = min(max_yaw_rate, max(-max_yaw_rate, yaw_gain * err))
        yaw[i] = (yaw[i] + rate * dt + math.pi) % (2.0 * math.pi) - math.pi
        if landing[i] and pos[i, 2] <= floor[i] and vel[i, 2] <= 0.0:
            touched[i] = True


@numba.njit(cache=True)
def flight_energy_step(
    vel: FloatArray,
    flying: BoolArray,
    power: FloatArray,
    electronics: FloatArray,
    climb_threshold: float,
    descent_threshold: float,
    dt_h: float,
    used: FloatArray,
) -> None:
    """Energy (Wh) each module draws this step: flight power of its phase (``power[i]`` is takeoff, cruise,
    landing in W) when flying, its electronics power otherwise; written to ``used``."""
    for i in range(vel.shape[0]):
        if flying[i]:
            vz = vel[i, 2]
            phase = 0 if vz > climb_threshold else (2 if vz < -descent_threshold else 1)
            used[i] = power[i, phase] * dt_h
        else:
            used[i] = electronics[i] * dt_h
