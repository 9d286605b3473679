"""The server's memory and answers under hostile input, against the same server after an honest upload.

A real ``harp serve`` process (as ``bench_server.py`` starts it). First an honest 2 MB cloud is uploaded and
mapped: the baseline. Then, one after the other, hostile clients send: an anonymous 300 MB JSON body
(streamed, no length), an anonymous 60 MB upload, an authorised 600 MB upload past ``HARP_MAX_UPLOAD_MB``,
clouds whose headers lie (10⁹ points in 13 kB, a LAZ counting 671 million records, 49 M PLY vertices behind
an empty face element, 20 M identical LAZ points padded past a bit per point), a viewer's 60 MB upload,
``--broken`` damaged clouds of every format; then 500 half-open connections and 6 concurrent layer reads.
The server's RSS is sampled every 20 ms (psutil). Printed: the answers by status, the peak RSS over the idle
server for the baseline and for the hostile phase, and their ratio.

    .venv/bin/python benchmarks/bench_hostile.py [--broken 200]
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import os
import random
import socket
import struct
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import numpy as np
import psutil
from bench_server import AUTH, free_port, serve  # the script's own folder is on sys.path

MB = 2**20


class PeakRss(threading.Thread):
    """Samples a process's resident memory (with its children) until stopped; keeps the peak."""

    def __init__(self, pid: int) -> None:
        super().__init__(daemon=True)
        self.process = psutil.Process(pid)
        self.peak = 0
        self.stop = threading.Event()

    def now(self) -> int:
        return self.process.memory_info().rss + sum(c.memory_info().rss for c in self.process.children(True))

    def run(self) -> None:
        while not self.stop.is_set():
            self.peak = max(self.peak, self.now())
            time.sleep(0.02)


def streamed(total: int, chunk: int = MB) -> Iterator[bytes]:
    yield b'{"name": "'
    for _ in range(total // chunk):
        yield b"a" * chunk
    yield b'"}'


def seed_files(folder: Path) -> dict[str, bytes]:
    import laspy
    import open3d as o3d

    points = np.random.default_rng(1).uniform(0.0, 5.0, (2000, 3))
    seeds = {}
    for name, options in ((".pcd", {}), (".ply", {}), (".xyz", {"write_ascii": True})):
        path = folder / f"seed{name}"
        o3d.io.write_point_cloud(str(path), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points)), **options)
        seeds[name] = path.read_bytes()
    for name in (".las", ".laz"):
        header = laspy.LasHeader(point_format=3, version="1.2")
        las = laspy.LasData(header)
        las.x, las.y, las.z = points.T
        las.write(folder / f"seed{name}")
        seeds[name] = (folder / f"seed{name}").read_bytes()
    return seeds


def damaged(data: bytes, rng: random.Random) -> bytes:
    out = bytearray(data)
    for _ in range(rng.randint(1, 3)):
        kind = rng.choice(["truncate", "flip", "splice"])
        if kind == "truncate":
            del out[rng.randint(0, len(out) - 1) :]
        elif kind == "flip" and out:
            for _ in range(rng.randint(1, 8)):
                out[rng.randrange(len(out))] = rng.randrange(256)
        else:
            at = rng.randint(0, len(out))
            out[at:at] = rng.randbytes(rng.randint(1, 64))
    return bytes(out)


def laz_bomb(folder: Path) -> dict[str, tuple[str, bytes]]:
    """20 M identical points as LAZ (a few hundred KB), padded to pass a bit-per-point check on the file."""
    import laspy

    header = laspy.LasHeader(point_format=3, version="1.2")
    las = laspy.LasData(header)
    zeros = np.zeros(20_000_000)
    las.x, las.y, las.z = zeros, zeros, zeros
    las.write(folder / "bomb.laz")
    data = (folder / "bomb.laz").read_bytes()
    return {"file": ("bomb.laz", data + b"\0" * (20_000_000 // 8 - len(data) + 4096))}


def half_open(port: int, count: int, fds: Callable[[], int]) -> str:
    """``count`` anonymous connections sending part of a request head: how many descriptors the server held
    at most, and after how long every one was closed."""
    before = fds()
    sockets = [socket.create_connection(("127.0.0.1", port)) for _ in range(count)]
    for s in sockets:
        s.sendall(b"GET /api/v1/health HTTP/1.1\r\nHost: x\r\n")
    held, started = fds(), time.perf_counter()
    for s in sockets:
        s.settimeout(120)
        with contextlib.suppress(OSError):  # a reset is a close too
            s.recv(256)
        s.close()
    closed_s = time.perf_counter() - started
    time.sleep(0.5)
    return f"{count} half-open: descriptors {before} -> {held} -> {fds()}, all closed after {closed_s:.1f} s"


def layer_reads(base: str, map_id: int, readers: int) -> str:
    """``readers`` concurrent JSON and npy reads of one layer, and /health's answer time meanwhile."""
    with ThreadPoolExecutor(readers + 1) as pool:
        reads = [
            pool.submit(
                httpx.get, f"{base}/maps/{map_id}/layers/slope", params={"format": fmt}, headers=AUTH, timeout=300
            )
            for fmt in ["json", "npy"] * (readers // 2)
        ]
        time.sleep(0.2)
        t0 = time.perf_counter()
        health = httpx.get(f"{base}/health", timeout=60).status_code
        health_s = time.perf_counter() - t0
        codes = collections.Counter(f.result().status_code for f in reads)
        sizes = sorted({len(f.result().content) // 1024 for f in reads})
    return f"{readers} layer reads: answers {dict(codes)}, sizes {sizes} KiB; /health {health} in {health_s:.2f} s"


def hostile(base: str, folder: Path, broken: int, watch: PeakRss) -> tuple[collections.Counter[str], dict[str, int]]:
    """The hostile requests; returns the answers by status and the peak RSS of each kind of request."""
    answers: collections.Counter[str] = collections.Counter()
    peaks: dict[str, int] = {}

    def note(what: str, response: httpx.Response) -> None:
        answers[f"{what} {response.status_code}"] += 1
        time.sleep(0.05)  # one more sample of the server after its answer
        peaks[what] = max(peaks.get(what, 0), watch.peak)
        watch.peak = watch.now()

    with httpx.Client(timeout=120) as http:
        note("anonymous 300 MB JSON", http.post(f"{base}/missions", content=streamed(300 * MB)))
        note("anonymous 60 MB upload", http.post(f"{base}/maps", files={"file": ("a.ply", b"\0" * 60 * MB)}))
        big = folder / "big.ply"
        with big.open("wb") as fh:
            fh.truncate(600 * MB)  # sparse: past HARP_MAX_UPLOAD_MB (512) without 600 MB on disk
        with big.open("rb") as fh:
            note("600 MB upload past the limit", http.post(f"{base}/maps", files={"file": fh}, headers=AUTH))
        liar = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 1000000000\nDATA ascii\n"
        note("PCD claiming 10^9 points", http.post(f"{base}/maps", files={"file": ("l.pcd", liar)}, headers=AUTH))
        seeds = seed_files(folder)
        vlrs = bytearray(seeds[".laz"])
        vlrs[100:104] = struct.pack("<I", 671_088_641)
        sent = {"file": ("v.laz", bytes(vlrs))}
        note("LAZ counting 671M records", http.post(f"{base}/maps", files=sent, headers=AUTH))
        face_bomb = (
            b"ply\nformat binary_little_endian 1.0\nelement face 0\nproperty list uchar int vertex_indices\n"
            b"element vertex 49000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
        ) + b"\0" * 12_000
        sent = {"file": ("f.ply", face_bomb)}
        note("PLY: 49M vertices behind face 0", http.post(f"{base}/maps", files=sent, headers=AUTH))
        note("padded LAZ: 20M identical points", http.post(f"{base}/maps", files=laz_bomb(folder), headers=AUTH))
        viewer = http.post(f"{base}/tokens", json={"name": "wall", "role": "viewer"}, headers=AUTH).json()["token"]
        sent = {"file": ("a.ply", b"\0" * 60 * MB)}
        note(
            "viewer's 60 MB upload",
            http.post(f"{base}/maps", files=sent, headers={"Authorization": f"Bearer {viewer}"}),
        )
        rng = random.Random(7)
        for _ in range(broken):
            suffix = rng.choice(sorted(seeds))
            sent = {"file": (f"broken{suffix}", damaged(seeds[suffix], rng))}
            note("damaged cloud", http.post(f"{base}/maps", files=sent, headers=AUTH))
    return answers, peaks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--broken", type=int, default=200, help="damaged cloud files to upload")
    args = parser.parse_args()
    from planner.ingest import write_point_cloud
    from planner.synthetic import flat_field

    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        port = free_port()
        server = serve(folder / "data", port)
        base = f"http://127.0.0.1:{port}/api/v1"
        try:
            time.sleep(1.0)
            watch = PeakRss(server.pid)
            idle = watch.now()
            watch.start()
            honest = folder / "honest.ply"
            write_point_cloud(flat_field(400.0, 20.0, seed=5), honest)
            with honest.open("rb") as fh:
                made = httpx.post(f"{base}/maps", files={"file": ("honest.ply", fh)}, headers=AUTH, timeout=600)
            assert made.status_code == 201, made.text
            baseline_peak = watch.peak
            watch.peak = 0
            started = time.perf_counter()
            answers, peaks = hostile(base, folder, args.broken, watch)
            hostile_s = time.perf_counter() - started
            fds = lambda: len(os.listdir(f"/proc/{server.pid}/fd"))  # noqa: E731
            connections = half_open(port, 500, fds)
            reads = layer_reads(base, made.json()["id"], 6)
            hostile_peak = max(peaks.values())
            watch.stop.set()
            alive = httpx.get(f"{base}/health", timeout=10).status_code
            size_mb = honest.stat().st_size / MB
        finally:
            server.terminate()
            server.wait(timeout=30)
    print(f"hostile inputs, {sum(answers.values())} requests in {hostile_s:.1f} s; answers:")
    for what, n in sorted(answers.items()):
        print(f"  {n:4d} x {what}")
    print(f"server RSS idle {idle / MB:.0f} MiB")
    print(f"  peak over idle, honest {size_mb:.1f} MB upload: {(baseline_peak - idle) / MB:+.0f} MiB")
    for what, peak in peaks.items():
        print(f"  peak over idle, {what + ':':<34} {(peak - idle) / MB:+.0f} MiB")
    print(f"  ratio hostile/honest peak:            {hostile_peak / baseline_peak:.2f}")
    print(connections)
    print(reads)
    print(f"/health after: {alive}")


if __name__ == "__main__":
    main()
