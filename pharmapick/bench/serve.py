"""The grasp-planner server under load: ``pharmapick-serve``, its defaults, against good, malformed, bomb requests.

``run(args)`` starts the server (the shipped policy, or ``--pack``) as a subprocess on a free localhost port with
its default limits, renders ``--frames`` frames of the policy's own cell (as ``python -m pharmapick.deploy frames``
does; PNG rgb and 16-bit depth), then runs ``--clients`` threads for ``--seconds``, each sending one request after
another on its own connection: a good request, a malformed one (``--bad`` of them: random bytes, a truncated PNG, a
frame of the wrong size, a NaN in K, an unknown field) or a bomb (``--bombs``: a 20,000 x 20,000 zero PNG as rgb, or a
16-bit one as depth, ~0.4 / 0.8 MB). A client answered 503 waits 0.1 s (sooner than the ``Retry-After`` of 1 s asks:
more pressure). It reports the requests and their status codes (all, and per kind), the 5xx answers (``server_busy``:
503, the admission's refusals; ``server_errors``: any other 5xx), the round-trip latency of the good requests answered
200 (p50, p99), how many of those chose the candidate the planner in this process chooses, and the server process's
resident memory (``/proc/PID/status``: VmRSS once it serves, VmHWM, the peak, at the end).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import struct
import subprocess
import sys
import threading
import time
import zlib
from pathlib import Path

import numpy as np

from pharmapick.validation import Allowed, checked

__all__ = ["add_arguments", "check", "run", "zero_png"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the server benchmark's options."""
    count = checked(int, Allowed(ge=1))
    share = checked(float, Allowed(ge=0, le=1))
    parser.add_argument("--clients", type=count, default=32, help="client threads, one connection each")
    parser.add_argument("--seconds", type=checked(float, Allowed(gt=0)), default=30.0, help="how long they send")
    parser.add_argument("--frames", type=count, default=8, help="distinct rendered frames of the good requests")
    parser.add_argument("--bad", type=share, default=0.2, help="share of malformed requests")
    parser.add_argument("--bombs", type=share, default=0.1, help="share of PNG bombs")
    parser.add_argument("--seed", type=checked(int, Allowed(ge=0)), default=9_100_000, help="first frame's seed")
    parser.add_argument("--pack", default=None, help="a policy pack (default: the shipped one)")


def check(args: argparse.Namespace) -> str | None:
    """--bad and --bombs leave room for good requests."""
    if args.bad + args.bombs > 0.9:
        return f"--bad {args.bad} and --bombs {args.bombs} leave under 0.1 of good requests"
    return None


def zero_png(width: int, height: int, bits: int = 8) -> bytes:
    """A grey PNG of ``width`` x ``height`` zeros (``bits`` 8 or 16) made without its pixels in memory: a
    decompression bomb (20,000 x 20,000 at 8 bits: ~400 KB that decode to 400 MB)."""
    total = (1 + width * bits // 8) * height  # each row: a filter byte and its samples, all zero
    chunk = bytes(min(total, 1 << 20))
    z = zlib.compressobj(9, zlib.DEFLATED, -15)
    block = z.compress(chunk) + z.flush(zlib.Z_FULL_FLUSH)  # refers to nothing before it: repeatable
    n, rest = divmod(total, len(chunk))
    adler = 1
    for _ in range(n):
        adler = zlib.adler32(chunk, adler)
    adler = zlib.adler32(bytes(rest), adler)
    idat = b"\x78\xda" + block * n + z.compress(bytes(rest)) + z.flush() + struct.pack(">I", adler)

    def chunk_of(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))

    ihdr = struct.pack(">IIBBBBB", width, height, bits, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk_of(b"IHDR", ihdr) + chunk_of(b"IDAT", idat) + chunk_of(b"IEND", b"")


def _memory_mb(pid: int) -> dict[str, float]:
    lines = Path(f"/proc/{pid}/status").read_text().splitlines()
    kb = {k: int(v.split()[0]) for k, v in (line.split(":", 1) for line in lines if line.startswith("Vm"))}
    return {"rss": kb["VmRSS"] / 1024, "peak": kb["VmHWM"] / 1024}


def _start_server(pack: str | None) -> tuple[subprocess.Popen, str]:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cmd = [sys.executable, "-m", "pharmapick.deploy.server", "--port", str(port)] + (["--pack", pack] if pack else [])
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env={**os.environ})
    return proc, f"http://127.0.0.1:{port}"


def _wait_ready(proc: subprocess.Popen, url: str, seconds: float = 300) -> None:
    import httpx

    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"the server exited: {proc.stderr.read().decode()[-500:]}")
        try:
            if httpx.get(f"{url}/health", timeout=2).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.3)
    raise RuntimeError(f"the server did not answer /health in {seconds:g} s")


def _requests(frames, planner) -> tuple[list[tuple[dict, int]], list[dict], list[dict]]:
    """(good requests with the candidate the planner chooses, malformed ones, bombs), as httpx keywords."""
    from pharmapick.deploy.frames import _png, decode_depth, encode_depth_png

    good, bad = [], []
    for frame, drug in frames:
        depth_png = encode_depth_png(frame.depth)
        camera = {"K": np.asarray(frame.K).tolist(), "T_world_cam": np.asarray(frame.T_world_cam).tolist()}
        if frame.table_height is not None:
            camera["table_height"] = float(frame.table_height)
        files = {"rgb": ("rgb.png", _png(frame.rgb)), "depth": ("depth.png", depth_png)}
        data = {"camera": json.dumps(camera), "drug": drug, "top_k": "3"}
        want = planner.plan(
            frame.rgb, decode_depth(depth_png), frame.K, frame.T_world_cam, drug, table_height=frame.table_height
        )
        good.append(({"files": files, "data": data}, want.best.candidate if want.best else -1))
    files, data = good[0][0]["files"], good[0][0]["data"]
    rgb_png = files["rgb"][1]
    nan_camera = json.dumps({**json.loads(data["camera"]), "K": [[float("nan")] * 3] * 3})
    for change in (
        {"rgb": ("rgb.png", np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())},
        {"rgb": ("rgb.png", rgb_png[: len(rgb_png) // 2])},
        {"rgb": ("rgb.png", _png(frames[0][0].rgb[::2, ::2]))},
        {"camera": nan_camera},
        {"topk": "3"},
    ):
        f, d = dict(files), dict(data)
        for k, v in change.items():
            (f if k in ("rgb", "depth") else d)[k] = v
        bad.append({"files": f, "data": d})
    bombs = [
        {"files": {**files, "rgb": ("rgb.png", zero_png(20_000, 20_000))}, "data": data},
        {"files": {**files, "depth": ("depth.png", zero_png(20_000, 20_000, 16))}, "data": data},
    ]
    return good, bad, bombs


def _client(url: str, until: float, seed: int, shares: tuple[float, float], kinds: tuple, log: list) -> None:
    import httpx

    good, bad, bombs = kinds
    rng = np.random.default_rng(seed)
    with httpx.Client(base_url=url, timeout=120) as client:
        while time.monotonic() < until:
            u = rng.random()
            kind = "bad" if u < shares[0] else "bomb" if u < shares[0] + shares[1] else "good"
            if kind == "good":
                req, want = good[rng.integers(len(good))]
            else:
                req, want = (bad if kind == "bad" else bombs)[rng.integers(len(bad) if kind == "bad" else 2)], None
            t = time.perf_counter()
            try:
                r = client.post("/plan", **req)
                status, body = r.status_code, r.content
            except httpx.HTTPError:
                status, body = 0, b""  # the connection broke (the server answered before reading the body)
            ms = 1e3 * (time.perf_counter() - t)
            right = None
            if kind == "good" and status == 200:
                best = json.loads(body)["grasps"]
                right = (best[0]["candidate"] if best else -1) == want
            log.append((kind, status, ms, right))
            if status == 503:
                time.sleep(0.1)


def run(args: argparse.Namespace) -> dict:
    """Load the server with mixed requests from ``--clients`` threads; see the module docstring."""
    from pharmapick.deploy.frames import render_frames
    from pharmapick.deploy.planner import GraspPlanner

    proc, url = _start_server(args.pack)
    try:
        planner = GraspPlanner.from_pretrained(args.pack)
        frames = render_frames(planner.source.config, args.frames, args.seed)
        kinds = _requests(frames, planner)
        _wait_ready(proc, url)
        start = _memory_mb(proc.pid)["rss"]
        log: list[tuple] = []
        until = time.monotonic() + args.seconds
        threads = [
            threading.Thread(target=_client, args=(url, until, args.seed + i, (args.bad, args.bombs), kinds, log))
            for i in range(args.clients)
        ]
        t0 = time.monotonic()
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        wall = time.monotonic() - t0
        memory = _memory_mb(proc.pid)
    finally:
        proc.terminate()
        proc.wait(30)
    by_status: dict[str, int] = {}
    by_kind: dict[str, dict[str, int]] = {}
    for kind, status, _, _ in log:
        by_status[str(status)] = by_status.get(str(status), 0) + 1
        per = by_kind.setdefault(kind, {})
        per[str(status)] = per.get(str(status), 0) + 1
    answered = [ms for kind, status, ms, _ in log if kind == "good" and status == 200]
    right = [r for *_, r in log if r is not None]
    return {
        "clients": args.clients,
        "seconds": round(wall, 1),
        "requests": len(log),
        "by_status": dict(sorted(by_status.items())),
        "by_kind": {k: dict(sorted(v.items())) for k, v in sorted(by_kind.items())},
        "server_busy_503": by_status.get("503", 0),
        "server_errors": sum(n for s, n in by_status.items() if s.startswith("5") and s != "503"),
        "broken_connections": by_status.get("0", 0),
        "good_200": len(answered),
        "good_200_per_s": round(len(answered) / wall, 1),
        "good_p50_ms": round(float(np.percentile(answered, 50)), 1) if answered else None,
        "good_p99_ms": round(float(np.percentile(answered, 99)), 1) if answered else None,
        "good_same_choice": f"{sum(right)}/{len(right)}",
        "server_rss_start_mb": round(start, 1),
        "server_peak_rss_mb": round(memory["peak"], 1),
        "memory_source": "/proc/PID/status of the server subprocess (VmRSS at start, VmHWM at the end)",
    }
