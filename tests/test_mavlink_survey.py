"""The scout's survey: lawn-mower geometry from the LiDAR swath, a QGC .plan the simulated scout flies over
MAVLink, and the cloud it scans becoming a terrain map."""

from __future__ import annotations

import asyncio
import json
import math

import numpy as np
import pytest

from backend.services.field_files import survey_file
from fleet.field_files import plan_items, plan_problems
from fleet.mavlink import FlyMission
from fleet.sim.team import StartPose
from planner.rasterize import build_terrain_map
from planner.survey import LidarFootprint, scan_from_poses, survey_coverage, survey_pattern
from planner.synthetic import field_course, scene_map
from planner.terrain import TerrainParams
from tests.mavlink_fixtures import adapter_for, sim_vehicles

FIELD = np.array([[0.0, 0.0], [18.0, 0.0], [18.0, 8.0], [0.0, 8.0]])


def test_swath_follows_the_mid360_footprint():
    lidar = LidarFootprint()
    assert lidar.swath_width_m(5.0) == pytest.approx(2 * 5.0 * math.tan(math.radians(60)))
    assert lidar.swath_width_m(35.0) == pytest.approx(2 * math.sqrt(40.0**2 - 35.0**2))  # the range limits it
    assert lidar.swath_width_m(0.0) == 0.0 and lidar.swath_width_m(41.0) == 0.0
    assert lidar.altitude_for_swath(lidar.swath_width_m(7.0)) == pytest.approx(7.0)
    assert lidar.widest_swath_m == pytest.approx(lidar.swath_width_m(20.0))  # R cos 60 = 20 m
    with pytest.raises(ValueError, match="more than the Livox Mid-360 covers"):
        lidar.altitude_for_swath(80.0)


@pytest.mark.parametrize("angle", [None, 30.0])
def test_lawn_mower_lines_share_the_overlap_asked_for(angle):
    area = np.array([[0.0, 0.0], [60.0, 0.0], [60.0, 35.0], [0.0, 35.0]])
    pattern = survey_pattern(area, overlap=0.3, altitude_m=4.0, angle_deg=angle)
    swath = 2 * 4.0 * math.tan(math.radians(60))
    assert pattern.swath_m == pytest.approx(swath) and pattern.line_spacing_m == pytest.approx(0.7 * swath)
    w = pattern.waypoints
    direction = np.array([math.cos(math.radians(pattern.angle_deg)), math.sin(math.radians(pattern.angle_deg))])
    lines = w.reshape(-1, 2, 2)
    for a, b in lines:
        u = (b - a) / np.linalg.norm(b - a)
        assert abs(direction[0] * u[1] - direction[1] * u[0]) < 1e-9  # every line runs along the angle
    normal = np.array([-direction[1], direction[0]])
    offsets = np.sort(lines[:, 0] @ normal)
    np.testing.assert_allclose(np.diff(offsets), pattern.line_spacing_m)  # adjacent lines share 30 % of a swath
    along = [(b - a) @ direction for a, b in lines]
    assert all(np.sign(along[k]) != np.sign(along[k + 1]) for k in range(len(along) - 1))  # back and forth
    assert survey_coverage(pattern, area) == 1.0
    by_spacing = survey_pattern(area, overlap=0.3, line_spacing_m=pattern.line_spacing_m, angle_deg=angle)
    assert by_spacing.altitude_m == pytest.approx(4.0)
    with pytest.raises(ValueError, match="not both"):
        survey_pattern(area, overlap=0.3, altitude_m=4.0, line_spacing_m=5.0)


def test_the_scout_flies_the_exported_survey_and_its_scan_becomes_the_map():
    scene = field_course()
    reference = scene_map(scene)
    export, figures = survey_file(FIELD, scene.geo_origin, overlap=0.5, altitude_m=2.5, home_m=(1.0, -1.0, 0.0))
    plan = json.loads(export.content)
    assert plan_problems(plan) == [] and figures["lines"] >= 1
    items = plan_items(plan)

    async def scenario():
        with sim_vehicles(start=StartPose(*scene.starts[0]), terrain=reference) as (vehicles, base):
            async with adapter_for(base, terrain=reference) as fleet:
                handle = await fleet.submit(FlyMission(module="scout", items=tuple(items), speed_mps=2.0))
                progress = handle.progress_updates()
                result = await handle.wait(60.0)
                fractions = [p.fraction for p in progress.pending()]
                current = fleet.client("scout").mission_current
            scan = vehicles.call(
                lambda t: (np.array([p.true_m for p in t.scan]), np.array([p.estimate_m for p in t.scan]))
            )
        return result, fractions, current, scan

    result, fractions, current, (true, est) = asyncio.run(scenario())
    assert result.ok, result.failure
    assert result.data["items_reached"] == list(range(len(items)))
    assert fractions == sorted(fractions) and fractions[-1] == 1.0 and current == len(items) - 1
    assert result.energy_wh["scout"] > 0
    cloud = scan_from_poses(scene.points, true, est, seed=1)
    scanned = build_terrain_map(
        cloud, TerrainParams(resolution_m=0.1), metadata={"geo_origin": scene.geo_origin.to_dict()}
    )
    # compare the two maps cell by cell where both saw the ground (their grids are aligned to 0.1 m)
    xs, ys = reference.grid.axes()
    gx, gy = np.meshgrid(xs, ys)
    i, j = scanned.grid.cell_of(gx, gy)
    inside = scanned.grid.contains(i, j)
    both = inside & reference.observed
    both[inside] &= scanned.observed[i[inside], j[inside]]
    diff = np.abs(scanned.elevation[i[both], j[both]] - reference.elevation[both])
    assert both.sum() > 0.85 * reference.observed.sum()
    assert np.median(diff) < 0.02 and np.percentile(diff, 95) < 0.08
