"""Smoke tests of the benchmark entry points (the speed figures live in the benchmarks, never in tests)."""

import json
import subprocess
import sys

import torch

from pharmapick.bench.__main__ import main


def test_env_bench_reports_its_keys(capsys):
    threads = torch.get_num_threads()
    try:
        assert main(["env", "--json", "--attempts", "5", "--warmup", "1"]) == 0
    finally:
        torch.set_num_threads(threads)
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("attempts_per_s", "render_fps", "physics_steps_per_s", "limit_attempts_per_s", "ratio"):
        assert out[key] > 0
    assert out["oracle_success_rate"] == 1.0  # scripted top-face-centre grasps
    assert 0 < out["ratio"] <= 1.05


def test_perception_bench_reports_its_keys(capsys):
    threads = torch.get_num_threads()
    try:
        assert main(["perception", "--json", "--images", "4", "--warmup", "1", "--scenes", "2"]) == 0
    finally:
        torch.set_num_threads(threads)
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("images_per_s", "p50_ms", "p95_ms", "candidates_per_image", "threads"):
        assert key in out
    assert out["threads"] == 1 and out["candidates_per_image"] > 4
    assert out["p95_ms"] >= out["p50_ms"] > 0


def test_bench_cli_rejects_unknown_benchmark():
    proc = subprocess.run([sys.executable, "-m", "pharmapick.bench", "gpu"], capture_output=True, text=True)
    assert proc.returncode != 0 and "invalid choice" in proc.stderr
