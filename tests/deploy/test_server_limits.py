"""The server's limits on an in-process uvicorn (threads of this process): bearer auth, admission and work slots,
the request time limit; and the CLI's refusals of bad limits."""

import json
import socket
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager

import httpx
import pytest

from pharmapick.deploy.server import create_app, main


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def _uvicorn(app):
    """``app`` on a real uvicorn on localhost, in a thread of this process."""
    import uvicorn

    port = _free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started:
        assert time.monotonic() < deadline and thread.is_alive(), "uvicorn did not start"
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(10)


class SlowPlanner:
    """The planner with ``seconds`` of sleep before each plan; ``started`` is set when a plan begins."""

    def __init__(self, planner, seconds: float) -> None:
        self._planner, self.seconds, self.started = planner, seconds, threading.Event()

    def __getattr__(self, name):
        return getattr(self._planner, name)

    def plan(self, *args, **kwargs):
        self.started.set()
        time.sleep(self.seconds)
        return self._planner.plan(*args, **kwargs)


@pytest.fixture(scope="module")
def good(planner, frames) -> dict:
    """A good request's parts (PNG rgb and depth)."""
    from pharmapick.deploy.frames import _png, encode_depth_png

    f = frames[5]
    camera = {"K": f["intrinsics"].tolist(), "T_world_cam": f["extrinsics"].tolist()}
    return {
        "files": {"rgb": ("rgb.png", _png(f["rgb"])), "depth": ("depth.png", encode_depth_png(f["depth"]))},
        "data": {"camera": json.dumps(camera), "drug": planner.catalogue.names[f["drug"]], "top_k": "2"},
    }


def _one_line(r: httpx.Response) -> str:
    detail = r.json()["detail"]
    assert isinstance(detail, str) and "\n" not in detail
    return detail


def test_a_token_guards_everything_but_a_health_that_says_nothing(planner, good):
    with _uvicorn(create_app(planner, token="s3cret-token")) as url:
        assert httpx.get(f"{url}/health", timeout=30).json() == {"status": "ok"}
        wrong = {"Authorization": "Bearer s3cret-tokeN"}
        assert httpx.get(f"{url}/health", headers=wrong, timeout=30).json() == {"status": "ok"}
        right = {"Authorization": "Bearer s3cret-token"}
        health = httpx.get(f"{url}/health", headers=right, timeout=30).json()
        assert health["model"]["catalogue"] == planner.catalogue.names and "manifest" in health
        for headers in ({}, wrong, {"Authorization": "s3cret-token"}, {"Authorization": "Basic czNjcmV0"}):
            r = httpx.post(f"{url}/plan", headers=headers, timeout=30, **good)
            assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
            assert _one_line(r) == "missing or wrong bearer token"
        assert httpx.get(f"{url}/openapi.json", timeout=30).status_code == 401
        r = httpx.post(f"{url}/plan", headers=right, timeout=30, **good)
        assert r.status_code == 200 and r.json()["reason"] == "ok"


def test_beyond_the_slots_and_the_queue_a_request_is_503_at_once(planner, good):
    slow = SlowPlanner(planner, 1.5)
    app = create_app(slow, max_concurrency=1, max_queue=1)
    admission = app.app  # BearerAuth(Admission(...))
    with _uvicorn(app) as url, ThreadPoolExecutor(2) as pool:
        first = pool.submit(httpx.post, f"{url}/plan", timeout=60, **good)
        assert slow.started.wait(30)
        queued = pool.submit(httpx.post, f"{url}/plan", timeout=60, **good)
        deadline = time.monotonic() + 10
        while admission.active < 2:
            assert time.monotonic() < deadline
            time.sleep(0.01)
        t = time.monotonic()
        r = httpx.post(f"{url}/plan", timeout=60, **good)
        assert r.status_code == 503 and r.headers["retry-after"] == "1" and "busy" in _one_line(r)
        assert time.monotonic() - t < 1.0  # answered while the first still plans (1.5 s), not queued
        assert httpx.get(f"{url}/health", timeout=5).status_code == 200  # health is never refused
        assert first.result().status_code == 200 and queued.result().status_code == 200


def test_past_the_time_limit_a_plan_is_504_a_wait_503_and_a_slow_body_408(planner, good):
    slow = SlowPlanner(planner, 1.2)
    with _uvicorn(create_app(slow, max_concurrency=1, max_queue=2, request_timeout_s=0.6)) as url:
        with ThreadPoolExecutor(2) as pool:
            first = pool.submit(httpx.post, f"{url}/plan", timeout=60, **good)
            assert slow.started.wait(30)
            waiting = httpx.post(f"{url}/plan", timeout=60, **good)  # no slot within 0.6 s
        assert waiting.status_code == 503 and waiting.headers["retry-after"] == "1"
        assert "past the time limit" in _one_line(waiting)
        late = first.result()
        assert late.status_code == 504 and _one_line(late) == "request over the server's time limit of 0.6 s"
        with socket.create_connection(("127.0.0.1", int(url.rsplit(":", 1)[1])), timeout=10) as s:
            s.sendall(b"POST /plan HTTP/1.1\r\nhost: x\r\ncontent-type: text/plain\r\ncontent-length: 1000\r\n\r\n")
            s.sendall(b"only some of it")
            answer = b""
            while b"time limit" not in answer:  # the head and the body may come in two segments
                part = s.recv(4096)
                if not part:
                    break
                answer += part
            answer = answer.decode()
        assert answer.startswith("HTTP/1.1 408") and "not received within the server's time limit" in answer
        slow.seconds = 0.0
        assert httpx.post(f"{url}/plan", timeout=60, **good).status_code == 200


def test_a_pixel_limit_of_the_app_applies_to_every_part(planner, good):
    from pharmapick.deploy.server import default_max_pixels

    assert default_max_pixels(planner) == {"rgb": 2**20, "depth": 2**20, "hires": 2**24}
    with _uvicorn(create_app(planner, max_pixels=256 * 255)) as url:
        r = httpx.post(f"{url}/plan", timeout=30, **good)
        assert r.status_code == 413 and _one_line(r) == "rgb is 256 x 256 = 65536 pixels, over the limit of 65280"
    with _uvicorn(create_app(planner, max_pixels=256 * 256)) as url:
        assert httpx.post(f"{url}/plan", timeout=30, **good).status_code == 200


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--token-file", "{tmp}/missing"], "--token-file {tmp}/missing: FileNotFoundError"),
        (["--token-file", "{tmp}/empty"], "--token-file {tmp}/empty is empty"),
        (["--token-file", "{tmp}"], "--token-file {tmp}: IsADirectoryError"),
        (["--max-pixels", "0"], "argument --max-pixels: 0: must be >= 1"),
        (["--max-pixels", "many"], "argument --max-pixels: 'many' is not an int"),
        (["--max-concurrency", "0"], "argument --max-concurrency: 0: must be >= 1"),
        (["--max-queue", "-1"], "argument --max-queue: -1: must be >= 0"),
        (["--request-timeout-s", "0"], "argument --request-timeout-s: 0: must be > 0"),
        (["--port", "70000"], "argument --port: 70000: must be in [0, 65535]"),
    ],
)
def test_bad_limits_are_one_line_and_exit_2_before_loading(tmp_path, capsys, argv, message):
    (tmp_path / "empty").write_text("\n  \n")
    assert main([a.format(tmp=tmp_path) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message.format(tmp=tmp_path) in err and err.strip().count("\n") == 0


def test_a_bomb_without_the_token_is_refused_unread(planner, good):
    from pharmapick.bench.serve import zero_png

    bomb = {"files": {**good["files"], "rgb": ("rgb.png", zero_png(20_000, 20_000))}, "data": good["data"]}
    with _uvicorn(create_app(planner, token="t")) as url:
        r = httpx.post(f"{url}/plan", timeout=30, **bomb)
        assert r.status_code == 401
        r = httpx.post(f"{url}/plan", timeout=30, headers={"Authorization": "Bearer t"}, **bomb)
        assert r.status_code == 413 and _one_line(r).startswith("rgb is 20000 x 20000")
