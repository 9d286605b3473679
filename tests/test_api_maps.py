"""Maps API: upload, list, read, layers, delete, and every bad input a client can send."""

from __future__ import annotations

import io

import numpy as np
import pytest
from sqlalchemy import func, select

from planner.ingest import write_point_cloud
from planner.synthetic import planner_case
from storage.models import MapRecord


@pytest.fixture(scope="module")
def case_cloud(tmp_path_factory):
    path = tmp_path_factory.mktemp("clouds") / "case2.ply"
    write_point_cloud(planner_case(2).points, path)
    return path


def upload(client, path, **form):
    with open(path, "rb") as fh:
        return client.post("/api/v1/maps", files={"file": (path.name, fh)}, data={"resolution": "0.25", **form})


def test_upload_list_get_layers_delete(api, case_cloud, monkeypatch):
    client, ctx = api
    response = upload(client, case_cloud, name="rolling")
    assert response.status_code == 201, response.text
    body = response.json()
    assert body["name"] == "rolling" and body["shape"] == [120, 120] and body["resolution"] == 0.25
    assert body["points_in"] == planner_case(2).points.shape[0]
    assert 0.9 < body["observed_fraction"] <= 1.0
    map_id = body["id"]
    assert [m["id"] for m in client.get("/api/v1/maps").json()["maps"]] == [map_id]
    assert client.get(f"/api/v1/maps/{map_id}").json() == body

    layer = client.get(f"/api/v1/maps/{map_id}/layers/elevation").json()
    assert layer["shape"] == [120, 120] and len(layer["values"]) == 120
    stored = ctx.store.get_map(ctx.sessions().get(MapRecord, map_id).content_hash)
    i, j = np.argwhere(stored.observed)[0]
    assert layer["values"][i][j] == pytest.approx(stored.elevation[i, j], abs=1e-5)
    unobserved = np.argwhere(~stored.observed)
    if unobserved.size:
        ui, uj = unobserved[0]
        assert layer["values"][ui][uj] is None
    obstacle = client.get(f"/api/v1/maps/{map_id}/layers/obstacle").json()
    assert sum(map(sum, obstacle["values"])) == int(stored.obstacle.sum())
    distance = client.get(f"/api/v1/maps/{map_id}/layers/ground_distance").json()  # how far from a return
    assert np.allclose(np.array(distance["values"], dtype=float), stored.ground_distance, atol=1e-5)
    assert distance["values"][i][j] == (0.0 if stored.count[i, j] > 0 else pytest.approx(stored.ground_distance[i, j]))
    # the same layer as a float32 array, with the map's frame in its headers
    binary = client.get(f"/api/v1/maps/{map_id}/layers/elevation", params={"format": "npy"})
    assert binary.status_code == 200 and binary.headers["content-type"] == "application/x-npy"
    array = np.load(io.BytesIO(binary.content), allow_pickle=False)
    assert array.dtype == np.float32 and array.shape == (120, 120)
    assert np.array_equal(np.isnan(array), ~stored.observed)
    assert np.allclose(array[stored.observed], stored.elevation[stored.observed], atol=1e-4)
    assert float(binary.headers["x-harp-resolution-m"]) == 0.25
    assert [float(v) for v in binary.headers["x-harp-origin-m"].split(",")] == body["origin"]
    monkeypatch.setattr("backend.routers.maps.MAX_JSON_LAYER_CELLS", 10_000)  # a layer too large for JSON
    refused = client.get(f"/api/v1/maps/{map_id}/layers/elevation")
    assert refused.status_code == 413 and "14,400 cells" in refused.json()["error"] and "format=npy" in refused.text
    assert client.get(f"/api/v1/maps/{map_id}/layers/elevation", params={"format": "npy"}).status_code == 200

    assert client.delete(f"/api/v1/maps/{map_id}").status_code == 204
    assert client.get(f"/api/v1/maps/{map_id}").status_code == 404
    assert not list((ctx.store.root / "maps").glob("*.npz"))  # its arrays went with it


@pytest.mark.parametrize(
    ("filename", "content", "form", "status", "message"),
    [
        ("cloud.txt", b"1 2 3\n", {}, 422, "unknown point-cloud extension"),
        ("cloud", b"1 2 3\n", {}, 422, "unknown point-cloud extension"),
        ("empty.pcd", b"", {}, 422, "the file is empty"),
        ("bad.ply", b"ply\nformat nonsense\n", {}, 422, "bad.ply: no points could be read"),
        ("bad.laz", b"LASF" + b"\0" * 40, {}, 422, "not a readable LAS/LAZ"),
        ("nan.xyz", b"nan nan nan\n", {}, 422, "NaN or infinite"),
        (
            "liar.pcd",
            b"FIELDS x y z\nSIZE 4 4 4\nPOINTS 1000000000\nDATA ascii\n0 0 0\n",
            {},
            422,
            "claims 1,000,000,000",
        ),
        ("dots.xyz", b"0 0 0\n1 1 0\n", {"voxel_size_m": "1e-9"}, 422, "too small for the cloud"),
        ("ok.xyz", b"0 0 0\n1 1 0\n", {"resolution": "0"}, 422, "resolution"),
        ("ok.xyz", b"0 0 0\n1 1 0\n", {"resolution": "-2"}, 422, "resolution"),
        ("ok.xyz", b"0 0 0\n1 1 0\n", {"resolution": "nan"}, 422, "resolution"),
        ("ok.xyz", b"0 0 0\n1 1 0\n", {"resolution": "abc"}, 422, "resolution"),
        ("ok.xyz", b"0 0 0\n1 1 0\n", {"resolution": "1e308"}, 422, "at most 100"),
        ("ok.xyz", b"0 0 0\n1 1 0\n", {"resolution": "fine"}, 422, "number of metres or 'auto'"),
        ("ok.xyz", b"0 0 0\n1 1 0\n", {"ground_slope": "-1"}, 422, "ground_slope"),
        ("far.xyz", b"0 0 0\n90000 90000 0\n", {"resolution": "0.1"}, 422, "coarser resolution"),
        ("ok.xyz", b"0 0 0\n1 1 0\n", {"geo_origin": "95,0"}, 422, "latitude"),
        ("../../etc/passwd.xyz", b"0 0 0\n0.1 0 0\n0 0.1 0\n", {}, 201, ""),
    ],
)
def test_bad_uploads_are_clear_4xx_and_leave_nothing(api, filename, content, form, status, message):
    client, ctx = api
    form = {"resolution": "0.5", **form}
    response = client.post("/api/v1/maps", files={"file": (filename, content)}, data=form)
    assert response.status_code == status, response.text
    if status != 201:
        assert message in response.json()["error"]
        with ctx.sessions() as session:
            assert session.scalar(select(func.count()).select_from(MapRecord)) == 0
        assert not list((ctx.store.root / "maps").glob("*"))
    else:
        assert response.json()["source_filename"] == filename  # kept as text, never used as a path
    assert not list((ctx.store.root / "uploads").glob("*"))


def test_a_cloud_too_sparse_still_gives_a_map_with_warnings(api):
    client, _ = api
    two = b"0 0 0\n1 1 0\n"
    response = client.post("/api/v1/maps", files={"file": ("two.xyz", two)}, data={"resolution": "0.1"})
    assert response.status_code == 201, response.text
    quality = response.json()["quality"]
    assert quality["ground_source"] == "filter" and quality["coverage"] < 0.05  # two cells of the 1.4 m between
    assert any("ground returns per cell at 0.1 m: use --resolution" in w for w in quality["warnings"])
    assert any("ground is known on 1.7% of the scanned area" in w for w in quality["warnings"])
    stated = client.post("/api/v1/maps", files={"file": ("two.xyz", two)}, data={"resolution": "auto"}).json()
    assert stated["quality"]["resolution_auto"] and stated["resolution"] == quality["suggested_resolution_m"]
    assert client.get(f"/api/v1/maps/{stated['id']}").json()["quality"] == stated["quality"]


def test_upload_limits(api_factory, tmp_path):
    client, _ = api_factory(max_upload_mb=0.001, max_points=10)
    big = tmp_path / "big.xyz"
    big.write_text("".join(f"{i} {i} 0\n" for i in range(200)))
    response = client.post("/api/v1/maps", files={"file": ("big.xyz", big.read_bytes())})
    assert response.status_code == 413 and "MiB" in response.json()["error"]
    small = tmp_path / "pts.xyz"
    small.write_text("".join(f"{i} {i} 0\n" for i in range(20)))
    response = client.post("/api/v1/maps", files={"file": ("pts.xyz", small.read_bytes())})
    assert response.status_code == 413 and "limit is 10" in response.json()["error"]


def test_unknown_ids_and_layers(api):
    client, _ = api
    assert client.get("/api/v1/maps/12345").json() == {"error": "map 12345 not found"}
    assert client.get("/api/v1/maps/abc").status_code == 422
    assert client.get("/api/v1/maps/1/layers/nonsense").status_code == 422
    assert client.delete("/api/v1/maps/777").status_code == 404


def test_first_start_loads_the_demo_map_once(api_factory):
    client, ctx = api_factory(demo_map=True)
    maps = client.get("/api/v1/maps").json()["maps"]
    assert [m["name"] for m in maps] == ["demo: field course (synthetic)"]
    assert maps[0]["shape"] == [80, 180] and maps[0]["geo_origin"]["lat_deg"] == pytest.approx(36.0014)
    from backend.services.maps import load_demo_map

    assert load_demo_map(ctx.sessions, ctx.store) is None  # not twice


def test_temporary_files_a_crash_left_are_removed_at_start(tmp_path):
    import os

    from backend.services.files import ContentStore

    store = ContentStore(tmp_path)
    (tmp_path / "uploads").mkdir()
    (tmp_path / "maps").mkdir()
    stale = [
        tmp_path / "uploads" / ".upload-abc.las",
        tmp_path / "maps" / ".incoming-x",
        tmp_path / "maps" / ".m.npz.q.tmp",
    ]
    fresh = tmp_path / "uploads" / ".upload-now.ply"
    kept = tmp_path / "maps" / ("a" * 64 + ".npz")
    for path in [*stale, fresh, kept]:
        path.write_bytes(b"x")
    for path in [*stale, kept]:
        os.utime(path, (0, 0))  # 1970: long before any request in progress
    assert store.remove_stale_temporaries() == 3
    assert not any(p.exists() for p in stale) and fresh.exists() and kept.exists()


def test_a_maps_heights_say_their_unit_and_datum(api, tmp_path):
    """A survey in North Carolina state plane feet with NAVD88 heights in feet: the map holds metres and says
    what they were and what they are measured from; a cloud without a CRS says it has none."""
    from tests.test_geo import _las_in

    client, _ = api
    survey = upload(client, _las_in(tmp_path / "survey.las", "EPSG:2264+6360"), resolution="1.0")
    assert survey.status_code == 201, survey.text
    heights = survey.json()["heights"]
    assert heights["source_crs"] == "EPSG:8768"  # EPSG's code for NC state plane (ftUS) + NAVD88 height (ftUS)
    assert heights["source_unit"] == "US survey foot"
    assert heights["vertical_datum"]["kind"] == "gravity-related"
    assert heights["vertical_datum"]["name"] == "NAVD88 height (ftUS)"
    assert survey.json()["elevation"]["min"] == pytest.approx(100 * 1200 / 3937, abs=0.05)
    amsl = heights["amsl"]  # NAVD88 lies within a metre or so of mean sea level: PX4's altitudes are the map's
    assert amsl["offset_m"] == 0.0 and amsl["origin_alt_amsl_m"] == 0.0 and -35 < amsl["geoid_height_m"] < -30
    local = tmp_path / "local.xyz"
    write_point_cloud(planner_case(1).points, local)
    plain = upload(client, local).json()["heights"]
    assert plain == {"source_crs": None, "source_unit": None, "vertical_datum": None, "amsl": None}
