"""``harp sim-vehicles``: the simulated team as six MAVLink vehicles on loopback UDP (PX4 SITL numbering)."""

from __future__ import annotations

import json
import signal
import threading
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from backend.cli.common import app, fail


def _start_pose(text: str | None, scene: Any) -> Any:
    from fleet.sim.team import StartPose

    if text is None:
        x, y = scene.starts[0] if scene is not None else (0.0, 0.0)
        return StartPose(float(x), float(y))
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        fail(f"--start must be X,Y[,Z[,HEADING_DEG]], got {text!r}")
    if not 2 <= len(values) <= 4:
        fail(f"--start must be X,Y[,Z[,HEADING_DEG]], got {text!r}")
    return StartPose(*values)


def _scout_cloud(vehicles: Any, reference: Any, path: Path) -> int:
    import numpy as np

    from planner.ingest import write_point_cloud
    from planner.survey import scan_from_poses

    poses = vehicles.call(lambda t: [(p.true_m, p.estimate_m) for p in t.scan])
    if not poses:
        typer.echo("the scout flew no survey: no cloud written", err=True)
        return 0
    true = np.array([p[0] for p in poses])
    est = np.array([p[1] for p in poses])
    cloud = scan_from_poses(reference, true, est)
    write_point_cloud(cloud, path)
    return int(cloud.shape[0])


@app.command("sim-vehicles")
def sim_vehicles_command(
    scene: Annotated[str | None, typer.Option(help="Synthetic scene whose map and scan the team lives on.")] = None,
    map_path: Annotated[Path | None, typer.Option("--map", help="A terrain map (.npz) instead of a scene.")] = None,
    start: Annotated[str | None, typer.Option(help="Assembled start X,Y[,Z[,HEADING_DEG]] (m, deg).")] = None,
    host: Annotated[str, typer.Option(help="Address the vehicles send to (loopback).")] = "127.0.0.1",
    base_port: Annotated[int, typer.Option(help="Module k sends to BASE_PORT + k (PX4 SITL: 14540).")] = 14540,
    gcs: Annotated[
        str | None, typer.Option(help="Also serve a ground station, e.g. udpout:127.0.0.1:14550 (QGroundControl).")
    ] = None,
    speed: Annotated[float, typer.Option(help="Simulated seconds per wall second.")] = 1.0,
    seed: Annotated[int, typer.Option(help="Random seed of the simulation.")] = 0,
    telemetry_hz: Annotated[float, typer.Option(help="Position and attitude messages per second.")] = 10.0,
    heartbeat_hz: Annotated[float, typer.Option(help="Heartbeats per second.")] = 1.0,
    lock_command: Annotated[
        str, typer.Option(help="How the locks are commanded: gripper, servo or relay.")
    ] = "gripper",
    lock_host: Annotated[
        str, typer.Option(help="Which flight controllers drive the locks: rover or payload.")
    ] = "rover",
    fault: Annotated[
        list[str] | None,
        typer.Option(help='A fault as JSON, e.g. {"kind": "link_loss", "module": "rover3", "after_s": 30}'),
    ] = None,
    duration: Annotated[float | None, typer.Option(help="Stop after this many wall seconds (default: Ctrl-C).")] = None,
    scout_cloud: Annotated[
        Path | None,
        typer.Option(help="On exit, write the scout's simulated scan of its surveys here (.ply .pcd .xyz)."),
    ] = None,
) -> None:
    """Run the simulated HARP team as MAVLink vehicles: module k (0 scout, 1-4 rovers, 5 payload) is system k+1 and
    sends to UDP HOST:(BASE_PORT + k); connect the fleet adapter (udpin) or MAVProxy/QGroundControl there."""
    from fleet.mavlink.autopilot import AutopilotTeam
    from fleet.mavlink.protocol import LockWiring
    from fleet.mavlink.sim_vehicles import SimVehicles, adapter_connections
    from fleet.sim.faults import Fault
    from planner.synthetic import SCENES, scene_map
    from planner.terrain import TerrainMap

    if scene is not None and map_path is not None:
        fail("give --scene or --map, not both")
    made = None
    terrain = None
    try:
        if scene is not None:
            if scene not in SCENES:
                fail(f"unknown scene {scene!r}; choose one of {', '.join(SCENES)}")
            made = SCENES[scene](seed)
            terrain = scene_map(made)
        elif map_path is not None:
            terrain = TerrainMap.load(map_path)
        if scout_cloud is not None and made is None:
            fail("--scout-cloud needs --scene (the scout scans the scene's terrain)")
        faults = [Fault.from_dict(json.loads(f)) for f in fault or []]
        team = AutopilotTeam(seed=seed, start=_start_pose(start, made), faults=faults, terrain=terrain)
        vehicles = SimVehicles(
            team,
            host=host,
            base_port=base_port,
            gcs=gcs,
            speed_factor=speed,
            telemetry_hz=telemetry_hz,
            heartbeat_hz=heartbeat_hz,
            locks=LockWiring(command=lock_command, host=lock_host),  # type: ignore[arg-type]
        )
    except (ValueError, OSError) as exc:
        fail(str(exc))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with vehicles:
        connections = adapter_connections(host, base_port)
        typer.echo(
            "simulated HARP vehicles running; connect with:\n"
            + "\n".join(f"  {m}: system {k + 1}, {url}" for k, (m, url) in enumerate(connections.items()))
            + (f"\n  ground station: {gcs}" if gcs else ""),
            err=True,
        )
        deadline = None if duration is None else time.monotonic() + duration
        try:
            while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
                stop.wait(0.2)
        except KeyboardInterrupt:
            pass
        if scout_cloud is not None and made is not None:
            count = _scout_cloud(vehicles, made.points, scout_cloud)
            if count:
                typer.echo(f"{scout_cloud}: {count:,} points from the scout's survey", err=True)
