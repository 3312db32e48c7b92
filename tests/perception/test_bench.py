"""Smoke test of the perception benchmark (speed figures live in the benchmark itself, not in tests)."""

import argparse

import torch

from pharmapick.bench.perception import _default_nets, add_arguments, run


def test_bench_runs_with_tiny_settings():
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["--images", "4", "--warmup", "1", "--scenes", "2", "--crop-size", "32"])
    threads = torch.get_num_threads()
    try:
        out = run(args)
        custom = run(args, *_default_nets(32))
    finally:
        torch.set_num_threads(threads)
    for key in ("images_per_s", "p50_ms", "p95_ms", "candidates_per_image", "threads"):
        assert key in out and key in custom
    assert out["threads"] == 1
    assert out["candidates_per_image"] > 4
    assert out["p95_ms"] >= out["p50_ms"] > 0
