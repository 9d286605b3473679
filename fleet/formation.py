"""Leader-follower formation control (paper, "Formation Flight" and Appendix "Formation-Control Derivation").

Node 0 is the leader (the payload in flight; rover 1 while docking), nodes ``1..N`` the followers. Follower
``i`` receives follower ``j``'s state when ``adjacency[i-1, j-1] = a_ij > 0`` and the leader's state when
``pinning[i-1] = b_i > 0``. With ``D = diag(sum_j a_ij)``, ``A = [a_ij]``, ``B = diag(b_i)``:

- ``H = D - A + B`` is nonsingular exactly when every follower is reachable from the leader, i.e. the
  graph has a directed spanning tree rooted at the leader; other graphs are rejected.
- consensus errors ``e = (H kron I_d)(p_F - r - 1 kron p_0)``, ``de = (H kron I_d)(v_F - 1 kron v_0)``
  (``(N, d)`` arrays here, row ``i-1`` is follower ``i``; metres and m/s);
- PD law ``u_i = a_0 - Kp e_i - Kd de_i`` (m/s^2), ``Kp, Kd`` symmetric positive definite ``(d, d)`` or
  positive scalars.

The error dynamics are ``dde = -(H kron Kp) e - (H kron Kd) de``. For an undirected follower graph (``A``
symmetric) ``H`` is symmetric positive definite and every pair of positive gains converges; a directed
graph can have complex eigenvalues of ``H`` that need ``Kd`` large enough relative to ``Kp``, so the
controller checks the closed loop (:func:`closed_loop_matrix`) and rejects gains that do not converge.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fleet.errors import FormationGraphError

FloatArray = NDArray[np.float64]


def _as_matrix_gain(gain: ArrayLike, d: int, name: str) -> FloatArray:
    """A scalar or ``(d, d)`` gain as a symmetric positive definite ``(d, d)`` matrix, or ``ValueError``."""
    g = np.asarray(gain, dtype=np.float64)
    if g.ndim == 0:
        g = float(g) * np.eye(d)
    if g.shape != (d, d) or not np.all(np.isfinite(g)):
        raise ValueError(f"{name} must be a positive scalar or a finite ({d}, {d}) matrix, got {g.shape}")
    if not np.allclose(g, g.T):
        raise ValueError(f"{name} must be symmetric")
    if np.linalg.eigvalsh(g).min() <= 0.0:
        raise ValueError(f"{name} must be positive definite (Kp, Kd > 0 in the paper), got {g.tolist()}")
    return g


def unreachable_followers(adjacency: ArrayLike, pinning: ArrayLike) -> list[int]:
    """Followers (1-based) that no directed path from the leader reaches; empty for a leader-rooted graph."""
    a = np.asarray(adjacency, dtype=np.float64)
    b = np.asarray(pinning, dtype=np.float64)
    reached = b > 0
    frontier: list[int] = [int(i) for i in np.flatnonzero(reached)]
    while frontier:
        j = frontier.pop()
        for i in np.flatnonzero((a[:, j] > 0) & ~reached):
            reached[i] = True
            frontier.append(int(i))
    return [int(i) + 1 for i in np.flatnonzero(~reached)]


def graph_matrix(adjacency: ArrayLike, pinning: ArrayLike) -> FloatArray:
    """``H = D - A + B`` (``(N, N)``) after checking the graph; raises :class:`FormationGraphError`.

    ``adjacency`` is ``(N, N)`` with ``a_ij >= 0`` and a zero diagonal; ``pinning`` is ``(N,)`` with
    ``b_i >= 0``. The graph must contain a directed spanning tree rooted at the leader.
    """
    a = np.asarray(adjacency, dtype=np.float64)
    b = np.asarray(pinning, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] == 0:
        raise FormationGraphError(f"adjacency must be a square (N, N) matrix, N >= 1, got shape {a.shape}")
    n = a.shape[0]
    if b.shape != (n,):
        raise FormationGraphError(f"pinning must have shape ({n},) to match adjacency, got {b.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise FormationGraphError("adjacency and pinning weights must be finite")
    if np.any(a < 0) or np.any(b < 0):
        raise FormationGraphError("adjacency weights a_ij and pinning weights b_i must be non-negative")
    if np.any(np.diag(a) != 0):
        raise FormationGraphError("adjacency must have a zero diagonal (no self-loops a_ii)")
    missing = unreachable_followers(a, b)
    if missing:
        raise FormationGraphError(
            "the formation graph has no directed spanning tree rooted at the leader: follower(s) "
            f"{missing} receive no information, directly or through other followers, from the leader "
            "(pin one of them with b_i > 0 or add an edge from a reached follower)"
        )
    return np.diag(a.sum(axis=1)) - a + np.diag(b)


def closed_loop_matrix(h: ArrayLike, kp: ArrayLike, kd: ArrayLike) -> FloatArray:
    """State matrix of ``[e; de]`` under the PD law: ``[[0, I], [-(H kron Kp), -(H kron Kd)]]``.

    ``kp`` and ``kd`` are ``(d, d)`` matrices; the result is ``(2 N d, 2 N d)``.
    """
    h = np.asarray(h, dtype=np.float64)
    kp = np.atleast_2d(np.asarray(kp, dtype=np.float64))
    kd = np.atleast_2d(np.asarray(kd, dtype=np.float64))
    nd = h.shape[0] * kp.shape[0]
    top = np.hstack([np.zeros((nd, nd)), np.eye(nd)])
    bottom = np.hstack([-np.kron(h, kp), -np.kron(h, kd)])
    return np.vstack([top, bottom])


def formation_errors(
    p_followers: ArrayLike,
    v_followers: ArrayLike,
    p_leader: ArrayLike,
    v_leader: ArrayLike,
    offsets: ArrayLike,
    h: ArrayLike,
) -> tuple[FloatArray, FloatArray]:
    """Consensus errors ``(e, de)``, each ``(N, d)``: metres and m/s.

    ``p_followers``, ``v_followers``, ``offsets`` are ``(N, d)`` (row ``i-1`` is follower ``i``, ``offsets``
    the desired ``r_i`` from the leader); ``p_leader``, ``v_leader`` are ``(d,)``; ``h`` is ``H`` from
    :func:`graph_matrix`. Equal to the paper's per-edge sum
    ``e_i = sum_j a_ij[(p_i - r_i) - (p_j - r_j)] + b_i (p_i - r_i - p_0)``.
    """
    h = np.asarray(h, dtype=np.float64)
    q = np.asarray(p_followers, dtype=np.float64) - np.asarray(offsets, dtype=np.float64)
    q = q - np.asarray(p_leader, dtype=np.float64)
    w = np.asarray(v_followers, dtype=np.float64) - np.asarray(v_leader, dtype=np.float64)
    return h @ q, h @ w


def formation_control(e: ArrayLike, de: ArrayLike, a_leader: ArrayLike, kp: ArrayLike, kd: ArrayLike) -> FloatArray:
    """PD law ``u_i = a_0 - Kp e_i - Kd de_i`` for every follower: ``(N, d)`` accelerations (m/s^2).

    ``kp``/``kd`` are ``(d, d)`` matrices (or scalars); ``a_leader`` is the leader's acceleration ``(d,)``.
    """
    a0 = np.asarray(a_leader, dtype=np.float64)
    return a0 - _apply_gain(kp, e) - _apply_gain(kd, de)


def _apply_gain(gain: ArrayLike, x: ArrayLike) -> FloatArray:
    """``gain x_i`` for every row ``x_i`` of ``x``: a scalar multiplies, a ``(d, d)`` matrix acts on rows."""
    g = np.asarray(gain, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    return g * x if g.ndim == 0 else x @ g.T


@dataclass(frozen=True)
class FormationController:
    """The paper's formation controller for one graph, offsets and gain pair, checked once at construction.

    ``offsets`` is ``(N, d)`` (m); ``kp`` (1/s^2) and ``kd`` (1/s) are positive scalars or SPD ``(d, d)``.
    Raises :class:`FormationGraphError` for a graph not rooted at the leader and ``ValueError`` for gains
    that are not positive definite or do not make the error dynamics converge on this graph.
    """

    adjacency: FloatArray
    pinning: FloatArray
    offsets: FloatArray
    kp: FloatArray
    kd: FloatArray
    h: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        h = graph_matrix(self.adjacency, self.pinning)
        offsets = np.asarray(self.offsets, dtype=np.float64)
        if offsets.ndim != 2 or offsets.shape[0] != h.shape[0] or not np.all(np.isfinite(offsets)):
            raise ValueError(f"offsets must be a finite ({h.shape[0]}, d) array, got shape {offsets.shape}")
        d = offsets.shape[1]
        kp = _as_matrix_gain(self.kp, d, "kp")
        kd = _as_matrix_gain(self.kd, d, "kd")
        worst = float(np.linalg.eigvals(closed_loop_matrix(h, kp, kd)).real.max())
        if worst >= 0.0:
            raise ValueError(
                f"gains kp, kd do not make the formation converge on this directed graph (closed-loop "
                f"eigenvalue with real part {worst:.3g} >= 0): raise kd relative to kp"
            )
        object.__setattr__(self, "adjacency", np.asarray(self.adjacency, dtype=np.float64))
        object.__setattr__(self, "pinning", np.asarray(self.pinning, dtype=np.float64))
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "kp", kp)
        object.__setattr__(self, "kd", kd)
        object.__setattr__(self, "h", h)

    @property
    def followers(self) -> int:
        return int(self.h.shape[0])

    def errors(
        self, p_followers: ArrayLike, v_followers: ArrayLike, p_leader: ArrayLike, v_leader: ArrayLike
    ) -> tuple[FloatArray, FloatArray]:
        """``(e, de)`` for the current states; see :func:`formation_errors`."""
        return formation_errors(p_followers, v_followers, p_leader, v_leader, self.offsets, self.h)

    def control(
        self,
        p_followers: ArrayLike,
        v_followers: ArrayLike,
        p_leader: ArrayLike,
        v_leader: ArrayLike,
        a_leader: ArrayLike,
    ) -> FloatArray:
        """Follower accelerations ``(N, d)`` (m/s^2) from the PD law."""
        e, de = self.errors(p_followers, v_followers, p_leader, v_leader)
        return formation_control(e, de, a_leader, self.kp, self.kd)

    def with_offsets(self, offsets: ArrayLike) -> FormationController:
        """The same graph and gains with new offsets ``r_i`` (e.g. the formation turned to a new heading)."""
        return FormationController(self.adjacency, self.pinning, np.asarray(offsets), self.kp, self.kd)


def ring_graph(n: int, *, pin_all: bool = True) -> tuple[FloatArray, FloatArray]:
    """An undirected ring among ``n`` followers (``a_ij = 1`` for neighbours) with every follower pinned
    (``pin_all``) or only follower 1; returns ``(adjacency, pinning)``. Symmetric, so any positive gains work.
    """
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    a = np.zeros((n, n))
    if n > 1:
        for i in range(n):
            for j in ((i + 1) % n, (i - 1) % n):
                if j != i:
                    a[i, j] = 1.0
    b = np.ones(n) if pin_all else np.eye(n)[0]
    return a, b
