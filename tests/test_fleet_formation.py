"""Formation control (paper, "Formation Flight" and Appendix): graph checks, consensus errors, PD law, convergence."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from fleet.errors import FormationGraphError
from fleet.formation import (
    FormationController,
    closed_loop_matrix,
    formation_control,
    formation_errors,
    graph_matrix,
    ring_graph,
    unreachable_followers,
)


def test_graph_matrix_of_a_chain_is_d_minus_a_plus_b():
    # leader -> follower 1 -> follower 2, with a weight 2 on the second edge
    a = np.array([[0.0, 0.0], [2.0, 0.0]])
    b = np.array([1.0, 0.0])
    h = graph_matrix(a, b)
    assert h.tolist() == [[1.0, 0.0], [-2.0, 2.0]]


def test_ring_graph_is_symmetric_and_pinned():
    a, b = ring_graph(4)
    assert a.tolist() == [[0, 1, 0, 1], [1, 0, 1, 0], [0, 1, 0, 1], [1, 0, 1, 0]]
    assert b.tolist() == [1, 1, 1, 1]
    assert graph_matrix(a, b).tolist() == [[3, -1, 0, -1], [-1, 3, -1, 0], [0, -1, 3, -1], [-1, 0, -1, 3]]


@pytest.mark.parametrize(
    ("adjacency", "pinning", "unreached"),
    [
        # follower 3 receives nothing at all
        ([[0, 0, 0], [1, 0, 0], [0, 0, 0]], [1, 0, 0], [3]),
        # followers 2 and 3 only listen to each other: a cycle cut off from the leader
        ([[0, 0, 0], [0, 0, 1], [0, 1, 0]], [1, 0, 0], [2, 3]),
        # nobody hears the leader
        ([[0, 1], [1, 0]], [0, 0], [1, 2]),
    ],
)
def test_graphs_without_a_spanning_tree_rooted_at_the_leader_are_rejected(adjacency, pinning, unreached):
    assert unreachable_followers(adjacency, pinning) == unreached
    with pytest.raises(FormationGraphError, match="no directed spanning tree rooted at the leader") as info:
        graph_matrix(adjacency, pinning)
    assert str(unreached) in str(info.value)
    with pytest.raises(ValueError, match="spanning tree"):  # FormationGraphError is a ValueError
        FormationController(np.array(adjacency, float), np.array(pinning, float), np.zeros((len(pinning), 3)), 1.0, 1.0)


def test_edges_point_from_the_sender_to_the_receiver():
    # a[1, 0] > 0: follower 2 receives follower 1, who hears the leader: rooted.
    assert unreachable_followers([[0, 0], [1, 0]], [1, 0]) == []
    # a[0, 1] > 0: follower 1 receives follower 2, who hears nobody: follower 2 is cut off.
    assert unreachable_followers([[0, 1], [0, 0]], [1, 0]) == [2]


@pytest.mark.parametrize(
    ("adjacency", "pinning", "message"),
    [
        ([[0, -1], [1, 0]], [1, 1], "non-negative"),
        ([[1, 0], [1, 0]], [1, 0], "zero diagonal"),
        ([[0, 1], [1, 0]], [1, 0, 0], "pinning must have shape"),
        ([[0, 1, 0], [1, 0, 0]], [1, 0], "square"),
        ([[0, np.nan], [1, 0]], [1, 0], "finite"),
    ],
)
def test_malformed_graphs_are_rejected(adjacency, pinning, message):
    with pytest.raises(FormationGraphError, match=message):
        graph_matrix(adjacency, pinning)


@pytest.mark.parametrize(
    ("kp", "kd", "message"),
    [
        (0.0, 1.0, "kp must be positive definite"),
        (1.0, -2.0, "kd must be positive definite"),
        (np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]]), 1.0, "kp must be symmetric"),
        (np.eye(2), 1.0, "kp must be a positive scalar or a finite"),
    ],
)
def test_gains_must_be_symmetric_positive_definite(kp, kd, message):
    a, b = ring_graph(4)
    with pytest.raises(ValueError, match=message):
        FormationController(a, b, np.zeros((4, 3)), kp, kd)


def test_errors_are_exactly_zero_at_the_desired_formation():
    # dyadic numbers: every sum and difference below is exact in binary floating point
    a = np.array([[0, 0.5, 0, 0], [0.5, 0, 1, 0], [0, 1, 0, 0.25], [0, 0, 0.25, 0]])
    b = np.array([1.0, 0.0, 0.0, 2.0])
    r = np.array([[1.5, 1.25, 0.0], [-1.5, 1.25, 0.0], [-1.5, -1.25, 0.0], [1.5, -1.25, -0.5]])
    p0 = np.array([10.25, -3.5, 2.0])
    v0 = np.array([0.75, 0.5, -0.125])
    a0 = np.array([0.0625, -0.25, 0.0])
    ctrl = FormationController(a, b, r, 2.0, 3.0)
    e, de = ctrl.errors(p0 + r, np.tile(v0, (4, 1)), p0, v0)
    assert np.array_equal(e, np.zeros((4, 3))) and np.array_equal(de, np.zeros((4, 3)))
    u = ctrl.control(p0 + r, np.tile(v0, (4, 1)), p0, v0, a0)
    assert np.array_equal(u, np.tile(a0, (4, 1)))


def test_stacked_errors_equal_the_papers_per_edge_sum():
    rng = np.random.default_rng(4)
    n, d = 4, 3
    a = rng.uniform(0, 2, (n, n)) * (rng.random((n, n)) < 0.6)
    np.fill_diagonal(a, 0.0)
    b = np.array([1.0, 0.0, 0.5, 0.0])
    p, v, r = rng.normal(size=(n, d)), rng.normal(size=(n, d)), rng.normal(size=(n, d))
    p0, v0 = rng.normal(size=d), rng.normal(size=d)
    h = np.diag(a.sum(axis=1)) - a + np.diag(b)
    e, de = formation_errors(p, v, p0, v0, r, h)
    for i in range(n):
        ei = sum(a[i, j] * ((p[i] - r[i]) - (p[j] - r[j])) for j in range(n)) + b[i] * (p[i] - r[i] - p0)
        dei = sum(a[i, j] * (v[i] - v[j]) for j in range(n)) + b[i] * (v[i] - v0)
        np.testing.assert_allclose(e[i], ei, atol=1e-12)
        np.testing.assert_allclose(de[i], dei, atol=1e-12)


def test_pd_law_with_matrix_gains():
    e = np.array([[1.0, 2.0, 0.0]])
    de = np.array([[0.0, 1.0, 1.0]])
    kp = np.diag([1.0, 2.0, 4.0])
    kd = np.diag([0.5, 0.5, 2.0])
    u = formation_control(e, de, np.array([0.0, 0.0, 1.0]), kp, kd)
    assert u.tolist() == [[-1.0, -4.5, -1.0]]


def simulate(ctrl: FormationController, p, v, *, seconds: float, dt: float = 0.005):
    """Followers as double integrators (zero-order hold on ``u``) under the PD law; the leader accelerates
    along a curve. Returns the largest position error from the desired formation at the start and over the
    last two seconds (m)."""
    p, v = p.copy(), v.copy()

    def leader(t):
        p0 = np.array([np.sin(0.3 * t), 0.2 * t, 0.1 * np.cos(0.5 * t)])
        v0 = np.array([0.3 * np.cos(0.3 * t), 0.2, -0.05 * np.sin(0.5 * t)])
        a0 = np.array([-0.09 * np.sin(0.3 * t), 0.0, -0.025 * np.cos(0.5 * t)])
        return p0, v0, a0

    initial = float(np.abs(p - ctrl.offsets - leader(0.0)[0]).max())
    late = 0.0
    for k in range(round(seconds / dt)):
        t = k * dt
        p0, v0, a0 = leader(t)
        u = ctrl.control(p, v, p0, v0, a0)
        p = p + v * dt + 0.5 * u * dt * dt
        v = v + u * dt
        if t > seconds - 2.0:
            late = max(late, float(np.abs(p - ctrl.offsets - leader(t + dt)[0]).max()))
    return initial, late


@st.composite
def rooted_graphs(draw, symmetric: bool):
    """A random follower graph with a directed spanning tree rooted at the leader (plus extra edges)."""
    n = draw(st.integers(1, 5))
    a = np.zeros((n, n))
    b = np.zeros(n)
    order = draw(st.permutations(list(range(n))))
    for pos, i in enumerate(order):
        parent = draw(st.integers(-1, pos - 1))  # -1: the leader; else an earlier follower of the tree
        weight = draw(st.floats(0.1, 3.0))
        if parent < 0:
            b[i] = weight
        else:
            a[i, order[parent]] = weight
    for i in range(n):
        for j in range(n):
            if i != j and draw(st.booleans()) and draw(st.booleans()):
                a[i, j] = draw(st.floats(0.1, 3.0))
    if symmetric:
        a = np.maximum(a, a.T)
    return a, b


def test_the_controllers_error_dynamics_are_the_closed_loop_matrix():
    """``dde = H (u - 1 kron a_0)`` for double-integrator followers must equal the stacked matrix's rows."""
    rng = np.random.default_rng(11)
    a = np.array([[0, 1.0, 0, 0], [0, 0, 2.0, 0], [0, 0, 0, 0.5], [0, 0, 0, 0]])
    b = np.array([0.0, 0.0, 0.0, 1.0])
    kp = np.diag([1.0, 2.0, 3.0])
    kd = np.diag([2.0, 2.5, 3.5])
    ctrl = FormationController(a, b, rng.normal(size=(4, 3)), kp, kd)
    p, v = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    p0, v0, a0 = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    e, de = ctrl.errors(p, v, p0, v0)
    dde = ctrl.h @ (ctrl.control(p, v, p0, v0, a0) - a0)
    m = closed_loop_matrix(ctrl.h, kp, kd)
    # the stacked state is col(e_i) then col(de_i), follower-major as in the paper's (H kron I_d)
    state = np.concatenate([e.reshape(-1), de.reshape(-1)])
    np.testing.assert_allclose((m @ state)[12:], dde.reshape(-1), atol=1e-12)
    np.testing.assert_allclose((m @ state)[:12], de.reshape(-1), atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(graph=rooted_graphs(symmetric=True), kp=st.floats(0.05, 20.0), kd=st.floats(0.05, 20.0))
def test_undirected_follower_graphs_converge_for_every_positive_gain_pair(graph, kp, kd):
    a, b = graph
    ctrl = FormationController(a, b, np.zeros((len(b), 3)), kp, kd)  # never rejected: symmetric H
    assert np.linalg.eigvalsh(ctrl.h).min() > 0
    assert np.linalg.eigvals(closed_loop_matrix(ctrl.h, ctrl.kp, ctrl.kd)).real.max() < 0


DIRECTED_CYCLE = (np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), np.array([1.0, 0.0, 0.0]))


@settings(max_examples=60, deadline=None)
@given(graph=rooted_graphs(symmetric=False), kp=st.floats(0.05, 20.0), kd=st.floats(0.05, 20.0))
@example(graph=DIRECTED_CYCLE, kp=10.0, kd=0.2)
@example(graph=DIRECTED_CYCLE, kp=1.0, kd=0.3)
@example(graph=DIRECTED_CYCLE, kp=10.0, kd=5.0)
def test_directed_leader_rooted_graphs_are_accepted_exactly_when_the_error_dynamics_converge(graph, kp, kd):
    a, b = graph
    h = graph_matrix(a, b)
    assert np.linalg.eigvals(h).real.min() > 0  # leader-rooted: every eigenvalue in the right half-plane
    worst = np.linalg.eigvals(closed_loop_matrix(h, kp * np.eye(3), kd * np.eye(3))).real.max()
    if worst < 0:
        FormationController(a, b, np.zeros((len(b), 3)), kp, kd)
    else:
        with pytest.raises(ValueError, match="do not make the formation converge"):
            FormationController(a, b, np.zeros((len(b), 3)), kp, kd)


@pytest.mark.parametrize(
    ("name", "graph", "kp", "kd"),
    [
        ("paper team: ring, all pinned", ring_graph(4), 2.0, 2.8),
        ("ring, one pinned", ring_graph(4, pin_all=False), 1.0, 3.0),
        ("directed chain 0->1->2->3->4", (np.eye(4, k=-1), np.eye(4)[0]), 1.5, 2.0),
    ],
)
@pytest.mark.parametrize("seed", [0, 1])
def test_followers_converge_from_perturbed_starts(name, graph, kp, kd, seed):
    a, b = graph
    rng = np.random.default_rng(seed)
    offsets = 1.26 * np.array([[1, 1, 0], [-1, 1, 0], [-1, -1, 0], [1, -1, 0]]) / np.sqrt(2)
    ctrl = FormationController(a, b, offsets, kp, kd)
    p = offsets + rng.uniform(-3, 3, (4, 3))
    v = rng.uniform(-1, 1, (4, 3))
    rate = -np.linalg.eigvals(closed_loop_matrix(ctrl.h, ctrl.kp, ctrl.kd)).real.max()
    initial, late = simulate(ctrl, p, v, seconds=min(60.0, 16.0 / rate), dt=0.01)
    assert initial > 0.5
    assert late < 1e-3 * initial, name


def test_gains_that_do_not_converge_on_a_directed_cycle_are_rejected():
    # leader -> 1 -> 2 -> 3 -> 1: H has complex eigenvalues; a tiny kd against a large kp oscillates apart.
    a = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    b = np.array([1.0, 0.0, 0.0])
    h = graph_matrix(a, b)
    assert np.abs(np.linalg.eigvals(h).imag).max() > 0.5
    with pytest.raises(ValueError, match="raise kd relative to kp"):
        FormationController(a, b, np.zeros((3, 3)), 10.0, 0.2)
    # the rejection is right: the same law really diverges
    e = np.ones((3, 1))
    de = np.zeros((3, 1))
    dt = 0.001
    for _ in range(20000):
        dde = -h @ (10.0 * e + 0.2 * de)
        de = de + dde * dt
        e = e + de * dt
    assert np.abs(e).max() > 10.0
    # and a damping large enough is accepted
    FormationController(a, b, np.zeros((3, 3)), 10.0, 5.0)
