"""Ground returns of unclassified clouds (SMRF): objects removed, steep ground kept, low noise ignored."""

from __future__ import annotations

import numpy as np
import pytest

from planner.errors import InputError
from planner.ground import fill_from_neighbours, ground_mask
from planner.terrain import GroundFilterParams


def grid_points(side_m: float, spacing_m: float, z) -> np.ndarray:
    """Points on a regular ``spacing_m`` lattice over ``[0, side_m)^2`` with heights ``z(x, y)``."""
    xs = np.arange(0.0, side_m, spacing_m) + spacing_m / 2
    x, y = (a.ravel() for a in np.meshgrid(xs, xs))
    return np.column_stack([x, y, z(x, y)])


def test_flat_ground_is_all_ground_and_a_box_on_it_is_not():
    ground = grid_points(30.0, 0.5, lambda x, y: np.zeros_like(x))
    box = grid_points(4.0, 0.5, lambda x, y: np.full_like(x, 2.0))
    box[:, :2] += 13.0  # a 4 x 4 m, 2 m tall box (a car, a hut) in the middle
    points = np.vstack([ground, box])
    mask = ground_mask(points)
    assert mask[: len(ground)].all()
    assert not mask[len(ground) :].any()


def test_a_steep_plane_keeps_its_returns_away_from_the_edge_it_rises_to():
    # 35 deg, far steeper than the opening's 0.15 tolerance: a plane is left alone by an opening, and the
    # slope-aware band keeps its returns. Within one window of the edge the plane rises to, the opening sees
    # a plateau's rim and cuts it (SMRF's own edge effect).
    points = grid_points(60.0, 0.5, lambda x, y: np.tan(np.radians(35.0)) * x)
    mask = ground_mask(points)
    assert mask[points[:, 0] < 60.0 - GroundFilterParams().window_m].all()
    assert mask.mean() > 0.9


def test_canopy_over_ground_is_removed():
    ground = grid_points(40.0, 1.0, lambda x, y: 0.1 * x)
    rng = np.random.default_rng(0)
    crowns = np.column_stack([rng.uniform(10, 30, (4000, 2)), np.zeros(4000)])
    crowns[:, 2] = 0.1 * crowns[:, 0] + rng.uniform(8.0, 15.0, 4000)
    mask = ground_mask(np.vstack([ground, crowns]))
    assert mask[: len(ground)].all() and not mask[len(ground) :].any()


def test_one_low_noise_return_does_not_drag_the_ground_down():
    points = np.vstack([grid_points(20.0, 0.5, lambda x, y: np.zeros_like(x)), [[10.2, 10.2, -40.0]]])
    mask = ground_mask(points)
    assert mask[:-1].all() and not mask[-1]


def test_a_single_point_and_a_single_row_are_handled():
    assert ground_mask(np.array([[1.0, 2.0, 3.0]])).tolist() == [True]
    row = np.column_stack([np.arange(50.0), np.zeros(50), np.zeros(50)])
    assert ground_mask(row).all()


def test_fill_from_neighbours_keeps_known_cells_and_fills_the_rest_between_them():
    values = np.array([[1.0, np.nan, 3.0], [np.nan, np.nan, np.nan], [1.0, np.nan, 3.0]])
    filled = fill_from_neighbours(values, np.isfinite(values))
    assert filled[0, 0] == 1.0 and filled[2, 2] == 3.0
    assert np.isfinite(filled).all() and filled.min() >= 1.0 and filled.max() <= 3.0
    constant = np.full((5, 7), np.nan)
    constant[2, 3] = 4.5
    assert (fill_from_neighbours(constant, np.isfinite(constant)) == 4.5).all()


def test_parameters_are_checked():
    with pytest.raises(InputError, match="cell_m"):
        GroundFilterParams(cell_m=0.0)
    with pytest.raises(InputError, match="window_m"):
        GroundFilterParams(cell_m=2.0, window_m=1.0)
    with pytest.raises(InputError, match="at most 200 cells"):  # one opening a cell: bounded cost
        GroundFilterParams(cell_m=0.01, window_m=18.0)
    with pytest.raises(InputError, match="scalar"):
        GroundFilterParams(scalar=-1.0)
    with pytest.raises(InputError, match="non-empty"):
        ground_mask(np.zeros((0, 3)))
