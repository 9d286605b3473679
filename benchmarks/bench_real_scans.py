"""Terrain maps on scans as they come: sparse flat fields, unclassified forest and hills, the scout's own sensor.

Each figure is printed beside a baseline built in the same run: the rasterizer as it was before the ground
filter and the density-robust observation (every return is ground, three returns to observe a cell, no
hole filling).

- Flat fields (400 returns/m² at 0.1 m, 100/m² at 0.2 m, 20 x 20 m): share of interior cells drivable, and
  whether the planner routes the 14 m diagonal on the ground.
- A synthetic forest on hills (unclassified, as a Livox Mid-360 delivers it) against its true ground, and
  lidR's ``Topography.laz`` with its classes ignored against its own class-2 returns (the 10th percentile
  of the class-2 returns of each cell, the same statistic the map keeps): share of compared cells more than
  0.5 m off, coverage of the scanned area, and recall (share of the cells holding class-2 returns whose
  ground the map knows).
- lidR's ``MixedConifer.laz`` thinned to an airborne scan's density, classes ignored: ground known with and
  without the TIN of sparse ground (``max_ground_gap_m``), against a TIN of the full file's ground class.
- The Mid-360 FAST-LIO map: its quality report.

    .venv/bin/python benchmarks/bench_real_scans.py [--lidar ../shared/data/lidar]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from planner.ingest import map_from_file
from planner.plan import plan
from planner.rasterize import build_terrain_map
from planner.synthetic import flat_field, forest_ground, forest_plot
from planner.terrain import TerrainMap, TerrainParams

BEFORE = {"min_returns": 3, "max_hole_cells": 0, "ground_filter": False}


def flat_fields() -> None:
    print("flat fields, 20 x 20 m: interior drivable share; ground route (3, 3) -> (17, 17)")
    for density, res in ((400, 0.1), (100, 0.2)):
        points = flat_field(density, 20.0, seed=1)
        for name, extra in (("before", BEFORE), ("now", {})):
            terrain = build_terrain_map(points, TerrainParams(resolution_m=res, **extra))
            edge = round(1.0 / res)  # a metre in from the edge: the scan's own border
            inner = (terrain.observed & ~terrain.obstacle)[edge:-edge, edge:-edge]
            route = plan(terrain, (17.0, 17.0), [(3.0, 3.0)]).routes[0]
            where = (
                f"ground {route.ground_length_m:.1f} m, air {route.air_length_m:.1f} m" if route.feasible else "none"
            )
            print(
                f"  {density:>4}/m² at {res} m  {name:<6}  drivable {inner.mean():6.1%}  "
                f"inferred {terrain.inferred.mean():5.1%}  route: {where}"
            )


def off_and_coverage(terrain: TerrainMap, reference: np.ndarray) -> tuple[float, float, float]:
    """Share of compared cells > 0.5 m off ``reference`` (NaN = none), coverage of the scan, recall."""
    both = terrain.observed & np.isfinite(reference)
    off = float((np.abs(terrain.elevation - reference)[both] > 0.5).mean())
    recall = float(both.sum() / max(np.isfinite(reference).sum(), 1))
    return off, float(terrain.metadata["quality"]["coverage"]), recall


def forest() -> None:
    points = forest_plot(100.0, seed=1)
    print(f"synthetic forest on hills, {len(points):,} unclassified returns over 100 x 100 m, against its true ground")
    for res in (1.0, 2.0):
        for name, extra in (("naive", BEFORE), ("filter", {})):
            t0 = time.perf_counter()
            terrain = build_terrain_map(points, TerrainParams(resolution_m=res, **extra))
            seconds = time.perf_counter() - t0
            i, j = np.indices(terrain.shape)
            truth = forest_ground(*terrain.grid.cell_centers(i, j))
            off, coverage, _ = off_and_coverage(terrain, truth)
            print(f"  {res} m  {name:<6}  > 0.5 m off {off:6.1%}  coverage {coverage:6.1%}  ({seconds:.2f} s)")


def topography(lidar: Path) -> None:
    path = lidar / "lidR_Topography.laz"
    if not path.is_file():
        print(f"skipped lidR_Topography.laz: {path} is absent")
        return
    print("lidR Topography.laz, classes ignored, against its own class-2 returns (PDAL SMRF: 1.6 % off at 2 m)")
    for res in (1.0, 2.0, 5.0):
        classified = map_from_file(path, TerrainParams(resolution_m=res, smoothing_radius_m=0.0, max_hole_cells=0))
        reference = np.where(classified.count > 0, classified.elevation, np.nan)
        for name, extra in (("naive", BEFORE), ("filter", {})):
            terrain = map_from_file(path, TerrainParams(resolution_m=res, use_classes=False, **extra))
            off, coverage, recall = off_and_coverage(terrain, reference)
            print(
                f"  {res} m  {name:<6}  > 0.5 m off {off:6.1%}  coverage {coverage:6.1%}  class-2 recall {recall:6.1%}"
            )


def sparse_canopy(lidar: Path) -> None:
    """lidR's MixedConifer thinned to an airborne scan's 1.5 returns/m² (0.14 ground returns/m²), classes
    ignored, against a TIN of the full file's class-2 returns: ground known where the thinned file has none."""
    import laspy
    from scipy.interpolate import LinearNDInterpolator

    path = lidar / "lidR_MixedConifer.laz"
    if not path.is_file():
        print(f"skipped lidR_MixedConifer.laz: {path} is absent")
        return
    las = laspy.read(path)
    xyz = np.column_stack([las.x, las.y, las.z]).astype(np.float64)
    ground = np.asarray(las.classification) == 2
    area = float(np.ptp(xyz[:, 0]) * np.ptp(xyz[:, 1]))
    rng = np.random.default_rng(0)
    keep = rng.random(len(xyz)) < np.where(ground, 0.14 * area / ground.sum(), 1.36 * area / (~ground).sum())
    points, thinned_ground = xyz[keep], ground[keep]
    tin = LinearNDInterpolator(xyz[ground, :2], xyz[ground, 2])
    print(
        f"lidR MixedConifer thinned to {keep.sum() / area:.2f} returns/m² ({thinned_ground.sum() / area:.2f} ground), "
        "classes ignored, against a TIN of the full file's ground class"
    )
    for res in (1.0, 2.0, None):
        for name, gap in (("measured", 0.0), ("TIN 3 m", 3.0)):
            terrain = build_terrain_map(points, TerrainParams(resolution_m=res, max_ground_gap_m=gap))
            i, j = np.indices(terrain.shape)
            reference = tin(*terrain.grid.cell_centers(i, j))
            both = terrain.observed & np.isfinite(reference)
            off = float((np.abs(terrain.elevation - reference)[both] > 0.5).mean())
            gi, gj = terrain.grid.cell_of(points[thinned_ground, 0], points[thinned_ground, 1])
            has_ground = np.zeros(terrain.shape, dtype=bool)
            has_ground[gi, gj] = True
            label = "auto" if res is None else f"{res} m"
            known, covered = terrain.observed.mean(), terrain.observed[has_ground].mean()
            print(
                f"  {label:<6} ({terrain.grid.resolution:g} m) {name:<9} ground known on {known:6.1%} of cells, "
                f"> 0.5 m off {off:5.1%}, file's ground cells covered {covered:6.1%}"
            )


def mid360(lidar: Path) -> None:
    path = lidar / "mid360_fastlio_scans.pcd"
    if not path.is_file():
        print(f"skipped mid360_fastlio_scans.pcd: {path} is absent")
        return
    for res in (0.5, None):
        q = map_from_file(path, TerrainParams(resolution_m=res)).metadata["quality"]
        label = "auto" if res is None else f"{res} m"
        print(
            f"Mid-360 FAST-LIO map at {label}: coverage {q['coverage']:.1%}, "
            f"median {q['returns_per_cell']['median']:g} returns/cell; warnings: {q['warnings']}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--lidar", type=Path, default=Path(__file__).resolve().parents[2] / "shared/data/lidar")
    args = parser.parse_args()
    flat_fields()
    forest()
    topography(args.lidar)
    sparse_canopy(args.lidar)
    mid360(args.lidar)


if __name__ == "__main__":
    main()
