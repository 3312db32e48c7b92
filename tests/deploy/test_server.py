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


class Served(str):
    """A server's URL, with the process id of the server (its memory is read from /proc)."""

    pid: int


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
    served = Served(url)
    served.pid = proc.pid
    yield served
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


def test_16_concurrent_requests_are_answered_or_told_to_retry(server, planner, frames):
    """Beyond 2 in work and 4 waiting a request is answered 503 with Retry-After at once; retried, all plan right."""
    reqs = [(f, planner.catalogue.names[f["drug"]]) for f in frames[:8]] * 2
    first = []

    def call(item):
        f, name = item
        for attempt in range(60):
            r = httpx.post(f"{server}/plan", timeout=120, **_request(f, name))
            if attempt == 0:
                first.append(r.status_code)
            if r.status_code != 503:
                return r
            assert r.headers["retry-after"] == "1" and "busy" in r.json()["detail"]
            time.sleep(0.2)
        raise AssertionError("no slot in 60 tries")

    with ThreadPoolExecutor(16) as pool:
        answers = list(pool.map(call, reqs))
    assert set(first) <= {200, 503}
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


def _rss_mb(pid: int) -> float:
    status = Path(f"/proc/{pid}/status").read_text()
    return int(next(line for line in status.splitlines() if line.startswith("VmRSS:")).split()[1]) / 1024


@pytest.fixture(scope="module")
def bombs() -> dict[str, bytes]:
    from pharmapick.bench.serve import zero_png

    return {"rgb": zero_png(20_000, 20_000), "depth": zero_png(20_000, 20_000, 16)}


def test_a_png_bomb_is_refused_from_its_header_without_the_memory(server, planner, frames, bombs):
    """The user's request: 20,000 x 20,000 zero PNGs (8-bit rgb, 16-bit depth; 1.2 MB) grew the server by 4.7 GB."""
    f = frames[7]
    name = planner.catalogue.names[f["drug"]]
    before = _rss_mb(server.pid)
    for part in ("rgb", "depth"):
        bomb = _request(f, name, **{part: (f"{part}.png", bombs[part])})
        with ThreadPoolExecutor(5) as pool:  # five at once
            answers = list(pool.map(lambda b: httpx.post(f"{server}/plan", timeout=60, **b), [bomb] * 5))
        assert {r.status_code for r in answers} <= {413, 503}
        detail = next(r for r in answers if r.status_code == 413).json()["detail"]
        assert detail == f"{part} is 20000 x 20000 = 400000000 pixels, over the limit of {16 * 256 * 256}"
    both = _request(f, name, rgb=("rgb.png", bombs["rgb"]), depth=("depth.png", bombs["depth"]))
    assert httpx.post(f"{server}/plan", timeout=60, **both).status_code == 413
    assert _rss_mb(server.pid) - before < 200
    assert httpx.post(f"{server}/plan", timeout=60, **_request(f, name)).status_code == 200


def _mutations(f: dict, name: str, rng: np.random.Generator, bombs: dict[str, bytes]):
    """Ways to spoil a good request, each alone enough for a 4xx: (label, function of (files, data))."""
    import cv2

    from pharmapick.bench.serve import zero_png
    from pharmapick.deploy.frames import _png, encode_depth_png

    rgb_png, depth_png = _png(f["rgb"]), encode_depth_png(f["depth"])
    oversized = [zero_png(1025, 1024), zero_png(3000, 2000, 16), bombs["rgb"], bombs["depth"]]

    def noise(n: int) -> bytes:
        return rng.integers(0, 256, int(n), dtype=np.uint8).tobytes()

    def cut(b: bytes) -> bytes:
        return b[: int(rng.integers(0, len(b) - 1))]

    def enc(ext: str, img: np.ndarray) -> bytes:
        return cv2.imencode(ext, img)[1].tobytes()

    cam = {"K": f["intrinsics"].tolist(), "T_world_cam": f["extrinsics"].tolist()}

    def camera(**change):
        return json.dumps({**cam, **change}, allow_nan=True)

    part = lambda k: k if rng.random() < 0.5 else ("rgb" if k == "depth" else "depth")  # noqa: E731
    lying = _npy(np.zeros((4, 4), np.float32))
    lying = lying.replace(b"(4, 4)", b"(9999999, 9)")
    out = [
        ("random bytes", lambda fs, d: fs.__setitem__(part("rgb"), ("x.png", noise(rng.integers(0, 4000))))),
        (
            "png signature + noise",
            lambda fs, d: fs.__setitem__(part("rgb"), ("x.png", b"\x89PNG\r\n\x1a\n" + noise(64))),
        ),
        ("jpeg soi + noise", lambda fs, d: fs.__setitem__(part("rgb"), ("x.jpg", b"\xff\xd8" + noise(200)))),
        ("npy magic + noise", lambda fs, d: fs.__setitem__(part("rgb"), ("x.npy", b"\x93NUMPY\x01\x00" + noise(80)))),
        ("truncated rgb png", lambda fs, d: fs.__setitem__("rgb", ("rgb.png", cut(rgb_png)))),
        ("truncated depth png", lambda fs, d: fs.__setitem__("depth", ("d.png", cut(depth_png)))),
        ("truncated rgb npy", lambda fs, d: fs.__setitem__("rgb", ("rgb.npy", cut(_npy(f["rgb"]))))),
        ("lying npy header", lambda fs, d: fs.__setitem__(part("depth"), ("d.npy", lying))),
        ("oversized", lambda fs, d: fs.__setitem__(part("rgb"), ("big.png", oversized[rng.integers(4)]))),
        ("16-bit rgb", lambda fs, d: fs.__setitem__("rgb", ("rgb.png", enc(".png", f["rgb"].astype(np.uint16) * 257)))),
        (
            "4-channel rgb npy",
            lambda fs, d: fs.__setitem__("rgb", ("rgb.npy", _npy(np.zeros((256, 256, 4), np.uint8)))),
        ),
        ("float rgb npy", lambda fs, d: fs.__setitem__("rgb", ("rgb.npy", _npy(f["rgb"].astype(np.float32))))),
        ("8-bit depth", lambda fs, d: fs.__setitem__("depth", ("d.png", rgb_png))),
        ("jpeg depth", lambda fs, d: fs.__setitem__("depth", ("d.jpg", enc(".jpg", f["rgb"])))),
        ("small rgb", lambda fs, d: fs.__setitem__("rgb", ("rgb.png", _png(f["rgb"][::2, ::2])))),
        ("small depth", lambda fs, d: fs.__setitem__("depth", ("d.npy", _npy(f["depth"][::2, ::2])))),
        ("inf depth", lambda fs, d: fs.__setitem__("depth", ("d.npy", _npy(np.full_like(f["depth"], np.inf))))),
        ("negative depth", lambda fs, d: fs.__setitem__("depth", ("d.npy", _npy(-f["depth"])))),
        ("int depth npy", lambda fs, d: fs.__setitem__("depth", ("d.npy", _npy(f["depth"].astype(np.int32))))),
        ("nan K", lambda fs, d: d.__setitem__("camera", camera(K=[[float("nan")] * 3] * 3))),
        ("huge K", lambda fs, d: d.__setitem__("camera", camera(K=[[1e999, 0, 1], [0, 1, 1], [0, 0, 1]]))),
        ("bigint K", lambda fs, d: d.__setitem__("camera", '{"K": [[1' + "0" * 5000 + "]]}")),
        ("bigint float K", lambda fs, d: d.__setitem__("camera", camera(K=[[10**400, 0, 1], [0, 1, 1], [0, 0, 1]]))),
        ("deep camera", lambda fs, d: d.__setitem__("camera", "[" * 100_000 + "]" * 100_000)),
        ("camera not an object", lambda fs, d: d.__setitem__("camera", json.dumps([1, 2, 3]))),
        ("camera garbage", lambda fs, d: d.__setitem__("camera", noise(50).decode("latin-1"))),
        ("nan table", lambda fs, d: d.__setitem__("camera", camera(table_height=float("nan")))),
        (
            "bad depth_scale",
            lambda fs, d: d.__setitem__("camera", camera(depth_scale=[0, -1, 1e999, "x"][rng.integers(4)])),
        ),
        ("T not rigid", lambda fs, d: d.__setitem__("camera", camera(T_world_cam=(np.eye(4) * 2).tolist()))),
        ("unknown field", lambda fs, d: d.__setitem__(["topk", "x", "rgb_png"][rng.integers(3)], "3")),
        ("unknown drug", lambda fs, d: d.__setitem__("drug", ["aspirin_9000", "", noise(8).hex()][rng.integers(3)])),
        (
            "bad top_k",
            lambda fs, d: d.__setitem__("top_k", ["0", "-1", "100000", "x", "1.5", "9" * 40][rng.integers(6)]),
        ),
        ("coded field", lambda fs, d: d.__setitem__(["today", "manifest"][rng.integers(2)], "2")),
        ("hires to uncoded", lambda fs, d: fs.__setitem__("hires", ("h.png", rgb_png))),
    ]
    for k in ("rgb", "depth"):
        out.append((f"no {k}", lambda fs, d, k=k: fs.pop(k)))
    for k in ("camera", "drug"):
        out.append((f"no {k}", lambda fs, d, k=k: d.pop(k)))
    return out


def test_fuzz_600_malformed_requests_are_4xx_one_line_then_a_good_one_plans_right(server, planner, frames, bombs):
    from pharmapick.deploy.frames import decode_depth, encode_depth_png

    rng = np.random.default_rng(37)
    f = frames[3]
    name = planner.catalogue.names[f["drug"]]
    mutations = _mutations(f, name, rng, bombs)
    seen: dict[int, int] = {}
    with httpx.Client(base_url=server, timeout=60) as client:
        for i in range(600):
            req = _request(f, name)
            picked = [mutations[j] for j in rng.choice(len(mutations), size=int(rng.integers(1, 4)), replace=False)]
            for _, spoil in picked:
                spoil(req["files"], req["data"])
            if i % 50 == 49:  # now and then the body is not even a form
                r = client.post("/plan", content=noise_body(rng), headers={"content-type": _form_type(rng)})
            else:
                r = client.post("/plan", **req)
            labels = [label for label, _ in picked]
            assert 400 <= r.status_code < 500, (labels, r.status_code, r.text)
            detail = r.json()["detail"]
            assert isinstance(detail, str) and detail and "\n" not in detail, (labels, detail)
            seen[r.status_code] = seen.get(r.status_code, 0) + 1
        good = client.post("/plan", **_request(f, name))
    assert set(seen) <= {400, 413, 422} and seen[422] > 400 and seen[413] > 5
    assert good.status_code == 200, good.text
    want = planner.plan(
        f["rgb"],
        decode_depth(encode_depth_png(f["depth"])),
        f["intrinsics"],
        f["extrinsics"],
        name,
        top_k=3,
        table_height=float(f["table_height"][0]),
    )
    got = good.json()
    assert [g["candidate"] for g in got["grasps"]] == [g.candidate for g in want.grasps]
    np.testing.assert_allclose(got["grasps"][0]["pose"], want.grasps[0].pose, atol=1e-6)


def noise_body(rng: np.random.Generator) -> bytes:
    return rng.integers(0, 256, int(rng.integers(0, 3000)), dtype=np.uint8).tobytes()


def _form_type(rng: np.random.Generator) -> str:
    return ["multipart/form-data; boundary=xyz", "multipart/form-data", "application/json", "text/plain"][
        rng.integers(4)
    ]
