"""pharmapick-serve: a real server on localhost, talked to with a real HTTP client."""

import io
import json
import os
import socket
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import numpy as np
import pytest
from deploy_helpers import coded_pack


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(*args: str):
    """``pharmapick-serve`` (the console script's main) with ``args``, until the generator is closed."""
    port = _free_port()
    exe = Path(sys.executable).with_name("pharmapick-serve")
    cmd = [str(exe)] if exe.is_file() else [sys.executable, "-m", "pharmapick.deploy.server"]
    proc = subprocess.Popen(
        [*cmd, "--port", str(port), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"server exited: {proc.stdout.read().decode()[-2000:]}")
        try:
            if httpx.get(f"{url}/health", timeout=2).status_code == 200:
                break
        except httpx.TransportError:
            time.sleep(0.5)
    else:
        proc.kill()
        raise RuntimeError("server did not start in 180 s")
    yield url
    proc.terminate()
    proc.wait(30)


@pytest.fixture(scope="module")
def server():
    """The shipped policy, a 2 MB body limit."""
    yield from _serve("--max-body-mb", "2")


@pytest.fixture(scope="module")
def coded_server(planner, tmp_path_factory):
    """A policy pack of coded stock (the default body limit: a tote's sensor PNG is ~15 MB)."""
    yield from _serve("--pack", str(coded_pack(planner, tmp_path_factory.mktemp("coded") / "pack")))


def _npy(a: np.ndarray) -> bytes:
    b = io.BytesIO()
    np.save(b, a)
    return b.getvalue()


def _request(f: dict, name, **change):
    from pharmapick.deploy.frames import encode_depth_png

    camera = {
        "K": f["intrinsics"].tolist(),
        "T_world_cam": f["extrinsics"].tolist(),
        "table_height": float(f["table_height"][0]),
    }
    files = {"rgb": ("rgb.npy", _npy(f["rgb"])), "depth": ("depth.png", encode_depth_png(f["depth"]))}
    data = {"camera": json.dumps(camera), "drug": name, "top_k": "3"}
    for k, v in change.items():
        (files if k in ("rgb", "depth") else data)[k] = v
    return {"files": files, "data": data}


def test_health_reports_the_model(server, planner):
    r = httpx.get(f"{server}/health", timeout=30)
    assert r.status_code == 200
    body = r.json()
    assert body["status"] == "ok" and body["model"]["algo"] == "self_ddpg"
    assert body["model"]["catalogue"] == planner.catalogue.names
    assert body["manifest"]["evaluation"]["episodes"] == 400


def test_plan_answers_what_the_planner_plans(server, planner, frames):
    f = frames[6]
    name = planner.catalogue.names[f["drug"]]
    r = httpx.post(f"{server}/plan", timeout=60, **_request(f, name))
    assert r.status_code == 200, r.text
    got = r.json()
    assert got["reason"] == "ok" and len(got["grasps"]) == 3
    assert got["grasps"][0]["candidate"] == f["candidate_index"]  # the depth PNG's 1 mm steps keep the choice
    np.testing.assert_allclose(got["grasps"][0]["pose"], f["grasp_pose"], atol=2e-3)


def test_16_concurrent_requests_all_answered(server, planner, frames):
    reqs = [(f, planner.catalogue.names[f["drug"]]) for f in frames[:8]] * 2

    def call(item):
        f, name = item
        return httpx.post(f"{server}/plan", timeout=120, **_request(f, name))

    with ThreadPoolExecutor(16) as pool:
        answers = list(pool.map(call, reqs))
    assert [a.status_code for a in answers] == [200] * 16
    assert [a.json()["grasps"][0]["candidate"] for a in answers] == [f["candidate_index"] for f, _ in reqs]


@pytest.mark.parametrize(
    "change, status, message",
    [
        ({"drug": "aspirin_9000"}, 422, "unknown drug"),
        ({"rgb": ("rgb.npy", _npy(np.zeros((10, 10, 2), np.uint8)))}, 422, "uint8 [H, W, 3]"),
        ({"depth": ("d.npy", _npy(np.full((256, 256), np.inf, np.float32)))}, 422, "infinite"),
        ({"depth": ("d.npy", _npy(np.zeros((100, 100), np.float32)))}, 422, "depth must be [H, W]"),
        ({"rgb": ("rgb.png", b"not an image")}, 422, "not a PNG/JPEG"),
        ({"rgb": ("rgb.png", b"")}, 422, "rgb is empty"),
        ({"depth": ("d.png", b"\x89PNG\r\n\x1a\n" + b"\0" * 64)}, 422, "not a PNG image"),
        ({"camera": "{"}, 422, "camera is not valid JSON"),
        ({"camera": '{"K": [[1]]}'}, 422, "camera"),
        ({"top_k": "many"}, 422, "top_k"),
        ({"top_k": "0"}, 422, "top_k must be"),
        ({"rgb": ("big.npy", b"\0" * (3 * 2**20))}, 413, "over the server's limit"),
    ],
)
def test_bad_requests_are_4xx_with_one_line_and_the_server_keeps_serving(
    server, planner, frames, change, status, message
):
    f = frames[7]
    r = httpx.post(f"{server}/plan", timeout=60, **_request(f, planner.catalogue.names[f["drug"]], **change))
    assert r.status_code == status, r.text
    detail = r.json()["detail"]
    assert message in detail and "\n" not in detail
    ok = httpx.post(f"{server}/plan", timeout=60, **_request(f, planner.catalogue.names[f["drug"]]))
    assert ok.status_code == 200


def test_missing_parts_and_a_bad_start_are_one_line(server, tmp_path, capsys):
    r = httpx.post(f"{server}/plan", timeout=30, data={"drug": "x"})
    assert r.status_code == 422 and "rgb" in r.json()["detail"] and "\n" not in r.json()["detail"]
    from pharmapick.deploy.server import main

    capsys.readouterr()
    assert main(["--checkpoint", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "is not a checkpoint" in err and err.strip().count("\n") == 0


@pytest.fixture(scope="module")
def coded_request(coded_frames):
    """A coded request's parts for frame 4: the hires sensor as PNG, the manifest as JSON."""
    from pharmapick.deploy.frames import _png

    f = coded_frames[4]
    req = _request(f, f["name"])
    req["files"]["hires"] = ("hires.png", _png(f["hires"]))
    req["data"]["manifest"] = json.dumps(f["manifest"])
    return f, req


def _coded(coded_request, **change):
    f, req = coded_request
    files, data = dict(req["files"]), dict(req["data"])
    for k, v in change.items():
        target = files if k in ("rgb", "depth", "hires") else data
        if v is None:
            target.pop(k, None)
        else:
            target[k] = v
    return {"files": files, "data": data}


def test_coded_plan_answers_what_the_planner_plans(coded_server, coded_planner, coded_request):
    f, _ = coded_request
    r = httpx.post(f"{coded_server}/plan", timeout=120, **_coded(coded_request, scale="13", today="2026-12-18"))
    assert r.status_code == 200, r.text
    got = r.json()
    want = coded_planner.plan(
        *(f[k] for k in ("rgb", "depth", "intrinsics", "extrinsics")),
        f["name"],
        top_k=3,
        hires=f["hires"],
        manifest=f["manifest"],
        table_height=float(f["table_height"][0]),
    )
    assert got["reason"] == "ok" and got["code"] == want.code and got["today"] == "2026-12-18"
    assert got["grasps"][0]["candidate"] == want.best.candidate == f["candidate_index"]
    health = httpx.get(f"{coded_server}/health", timeout=30).json()
    assert health["model"]["identity"]["by"] == "code" and health["manifest"]["identity"]["coded_stock"]


@pytest.mark.parametrize(
    "change, message",
    [
        ({"hires": None}, "full-resolution sensor"),
        ({"hires": ("hires.png", b"not an image")}, "hires: not a PNG/JPEG"),
        ({"hires": ("hires.npy", _npy(np.zeros((64, 64, 3), np.uint8)))}, "not a whole multiple"),
        ({"scale": "12"}, "at scale 12"),
        ({"scale": "x"}, "scale"),
        ({"manifest": "{"}, "manifest is not valid JSON"),
        ({"manifest": '{"skus": []}'}, "must list the tote's SKUs"),
        ({"manifest": '["nothing_known"]'}, "give its gtin and size_mm"),
        ({"today": "tomorrow"}, "ISO date"),
        ({"drug": "aspirin_9000"}, "the tote's manifest"),
    ],
)
def test_bad_coded_requests_are_one_line_4xx(coded_server, coded_request, change, message):
    r = httpx.post(f"{coded_server}/plan", timeout=120, **_coded(coded_request, **change))
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert message in detail and "\n" not in detail


def test_an_uncoded_server_refuses_coded_fields(server, planner, frames):
    f = frames[7]
    req = _request(f, planner.catalogue.names[f["drug"]], today="2026-12-18")
    r = httpx.post(f"{server}/plan", timeout=60, **req)
    assert r.status_code == 422 and "for coded stock" in r.json()["detail"]
