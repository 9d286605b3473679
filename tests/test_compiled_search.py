"""The search compiled ahead of time (`harp compile`): the same values and routes as numba's JIT, a CLI
process that plans without loading numba, and a key that retires the module when the search's source changes."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from planner import compiled, search
from planner.lattice import build_lattice
from planner.plan import plan
from planner.platforms import platform_model
from planner.synthetic import planner_case, scene_map
from tests.cli_helpers import HARP, ROOT
from tests.planner_helpers import random_map

# One worker: two tests read or build the module in planner/__pycache__, and must not race each other there.
pytestmark = pytest.mark.xdist_group("compiled-search")
NO_COMPILER = shutil.which("cc") is None and shutil.which("gcc") is None


def _build_in_a_process(directory):
    """What `harp compile` does, into ``directory``: a fresh process, so the kernels have one signature each."""
    code = "import sys, pathlib; from planner import compiled; print(compiled.build(pathlib.Path(sys.argv[1])))"
    done = subprocess.run(
        [sys.executable, "-c", code, str(directory)], capture_output=True, text=True, cwd=ROOT, timeout=300
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


@pytest.fixture(scope="module")
def kernels(tmp_path_factory):
    """A directory holding the compiled kernels of the current source."""
    if NO_COMPILER:
        pytest.skip("harp compile needs a C compiler (cc, gcc)")
    directory = tmp_path_factory.mktemp("kernels")
    _build_in_a_process(directory)
    return directory


@pytest.fixture(scope="module")
def case_maps():
    return {case: (planner_case(case), scene_map(planner_case(case))) for case in (1, 2, 3)}


@pytest.mark.parametrize("case", [1, 2, 3])
@pytest.mark.parametrize("platform", ["harp", "monolithic", "aerial", "ground"])
def test_compiled_kernels_plan_as_the_jit_does(kernels, case_maps, case, platform):
    scene, terrain = case_maps[case]
    jit = plan(terrain, scene.goal, list(scene.starts), platform=platform).to_dict()
    with compiled.compiled_kernels(kernels) as compiled_on:
        aot = plan(terrain, scene.goal, list(scene.starts), platform=platform).to_dict()
    assert compiled_on
    assert aot == jit
    if platform != "ground":
        assert any(r["feasible"] for r in aot["routes"])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compiled_kernels_route_as_the_jit_does_on_random_maps(kernels, seed):
    """Small random maps and a vehicle smaller than a cell: obstacles, holes and unsafe cells everywhere."""
    terrain = random_map(seed, rows=30, cols=36, res=1.0)
    tiny = {"lattice": {"vehicle_length_m": 0.5, "vehicle_width_m": 0.5, "rover_size_m": 0.25}}
    free = np.argwhere(terrain.observed & ~terrain.obstacle)
    rng = np.random.default_rng(seed)
    goal, *starts = (tuple(terrain.grid.cell_centers(*free[k])) for k in rng.choice(len(free), 6, replace=False))
    goal, starts = tuple(map(float, goal)), [tuple(map(float, s)) for s in starts]
    jit = plan(terrain, goal, starts, overrides=tiny).to_dict()
    with compiled.compiled_kernels(kernels):
        aot = plan(terrain, goal, starts, overrides=tiny).to_dict()
    assert aot == jit
    assert sum(r["feasible"] for r in aot["routes"]) >= 3


def test_the_cost_to_go_is_bitwise_the_jits(kernels):
    scene = planner_case(1)
    terrain = scene_map(scene)
    lattice = build_lattice(terrain, platform_model("harp"))
    goal = terrain.grid.cell(*scene.goal)
    jit = search.cost_to_go(lattice, goal)
    with compiled.compiled_kernels(kernels):
        aot = search.cost_to_go(lattice, goal)
        route = aot.states_from(aot.start_state(*terrain.grid.cell(*scene.starts[0])))
    assert np.isfinite(aot.value).sum() > 50_000
    np.testing.assert_array_equal(aot.value, jit.value)
    np.testing.assert_array_equal(route, jit.states_from(jit.start_state(*terrain.grid.cell(*scene.starts[0]))))
    assert route.size > 10


def test_the_key_follows_the_search_source(tmp_path, monkeypatch):
    for name in compiled.SOURCES:
        shutil.copy(ROOT / "planner" / name, tmp_path / name)
    monkeypatch.setattr(compiled, "_PACKAGE", tmp_path)
    before = compiled.module_name()
    assert before == compiled.module_name()
    with open(tmp_path / "search_kernels.py", "a") as f:
        f.write("\n# an edit\n")
    assert compiled.module_name() != before
    assert compiled.load(tmp_path) is None  # no module for the edited source: the JIT runs


def test_a_folder_that_cannot_be_written_is_a_compile_error(tmp_path):
    blocked = tmp_path / "a-file"
    blocked.write_text("")
    with pytest.raises(compiled.CompileError, match="cannot write the compiled search to"):
        compiled.build(blocked / "kernels")


def test_a_stale_or_broken_module_is_not_loaded(tmp_path):
    compiled.module_path(tmp_path).write_bytes(b"not an extension module")
    assert compiled.load(tmp_path) is None


@pytest.mark.skipif(NO_COMPILER, reason="harp compile needs a C compiler (cc, gcc)")
def test_harp_plan_runs_without_numba_once_compiled(tmp_path):
    """The user's `harp compile` then `harp plan`: the plan is the JIT's, and numba is never imported."""
    if compiled.load() is None:
        _build_in_a_process(compiled.default_directory())
    scene = planner_case(1)
    path = tmp_path / "case1.npz"
    scene_map(scene).save(path)
    args = ["plan", str(path), "--goal", "{},{}".format(*scene.goal), "--json"]
    for start in scene.starts:
        args += ["--start", "{},{}".format(*start)]
    done = subprocess.run(
        [sys.executable, "-X", "importtime", *HARP[1:], *args], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert done.returncode == 0, done.stderr
    imported = {line.rsplit("|", 1)[-1].strip() for line in done.stderr.splitlines() if line.startswith("import time")}
    assert {"numpy", "planner.search"} <= imported
    assert not {m for m in imported if m.split(".")[0] in ("numba", "scipy", "fastapi")}
    jit = plan(scene_map(scene), scene.goal, list(scene.starts)).to_dict()
    assert json.loads(done.stdout) == json.loads(json.dumps(jit))


def test_harp_compile_without_a_compiler_is_one_line_and_exit_1():
    """The module in place stays (a failed build writes nothing), and the message says what is missing."""
    before = sorted(compiled.default_directory().glob("harp_search_*"))
    env = {**os.environ, "CC": "/nonexistent/cc", "PYTHONPATH": str(ROOT)}
    done = subprocess.run([*HARP, "compile"], capture_output=True, text=True, cwd=ROOT, env=env, timeout=300)
    assert done.returncode == 1
    assert "Traceback" not in done.stderr
    assert done.stderr.strip().splitlines()[-1].startswith("harp: error: could not compile the search kernels")
    assert "C compiler" in done.stderr and done.stdout == ""
    assert sorted(compiled.default_directory().glob("harp_search_*")) == before
