"""Smoke tests of the benchmark entry points (the speed figures live in the benchmarks, never in tests)."""

import json
import re

import pytest
import torch

from pharmapick.bench.__main__ import main


def _bench(capsys, argv: list[str]) -> dict:
    """Run one benchmark through its CLI (which sets 1 torch thread; restored after) and return its JSON line."""
    threads = torch.get_num_threads()
    try:
        assert main(argv) == 0
    finally:
        torch.set_num_threads(threads)
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_env_bench_reports_its_keys(capsys):
    out = _bench(capsys, ["env", "--json", "--attempts", "5", "--warmup", "1"])
    for key in ("attempts_per_s", "render_fps", "physics_steps_per_s", "limit_attempts_per_s", "ratio"):
        assert out[key] > 0
    assert out["oracle_success_rate"] == 1.0  # scripted top-face-centre grasps
    assert 0 < out["ratio"] <= 1.05


def test_perception_bench_reports_its_keys(capsys):
    out = _bench(capsys, ["perception", "--json", "--images", "4", "--warmup", "1", "--scenes", "2"])
    for key in ("images_per_s", "p50_ms", "p95_ms", "candidates_per_image", "threads"):
        assert key in out
    assert out["threads"] == 1 and out["candidates_per_image"] > 4
    assert out["p95_ms"] >= out["p50_ms"] > 0


def test_bench_cli_rejects_unknown_benchmark(capsys):
    assert main(["gpu"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "invalid choice" in err[0]


@pytest.mark.slow
def test_learner_bench_reports_update_and_throughput_keys(capsys):
    tiny = [
        "trainer.attempts_per_batch=8",
        "trainer.warmup_attempts=8",
        "trainer.eval_every=0",
        "trainer.eval_episodes=2",
        "trainer.checkpoint_every=0",
        "perception.crop_size=32",
        "buffer.capacity=256",
        "recording.mode=off",
    ]
    args = ["learner", "--json", "--workers", "1", "--collect-attempts", "16", "--updates", "3"]
    out = _bench(capsys, [*args, "--attempts", "24", *tiny])
    assert out["algo"] == "self_ddpg" and out["threads"] == 1 and out["batch_size"] == 64
    assert out["update_ms"] >= out["forward_ms"] > 0 and out["backward_ms"] > 0 and out["sample_ms"] > 0
    assert out["collect_attempts_per_s"] > 0 and out["train_attempts_per_s"] > 0
    assert abs(out["ratio"] - out["train_attempts_per_s"] / out["collect_attempts_per_s"]) < 0.01


@pytest.mark.slow
def test_disk_bench_measures_and_projects_with_its_arithmetic(capsys):
    tiny = [
        "trainer.attempts_per_batch=8",
        "trainer.warmup_attempts=8",
        "trainer.batch_size=8",
        "trainer.eval_every=16",
        "trainer.eval_episodes=2",
        "trainer.checkpoint_every=16",
        "perception.crop_size=32",
        "buffer.capacity=40",
        "checkpoint.keep=2",
        "recording.every=4",
    ]
    assert main(["disk", "--json", "--attempts", "32", "--target", "64", *tiny]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    measured, projected = out["measured_bytes"], out["projected_bytes"]
    assert measured["total"] >= measured["checkpoints"] + measured["episodes_mcap"] + measured["logs"] > 0
    # 32 attempts: training episodes 0, 4, ..., 28 and 2 evaluations x 2 episodes are recorded
    assert out["recorded_episodes"] == 8 + 4
    # 64 attempts: 16 training episodes, 4 evaluations x 2; the buffer is capped at its capacity of 40 rows
    m = re.fullmatch(r"\(2 \+ 1\) x (\d+) \+ 40 x (\d+)", out["arithmetic"]["checkpoints"])
    assert m and abs(projected["checkpoints"] - (3 * int(m[1]) + 40 * int(m[2]))) <= 40
    assert out["arithmetic"]["episodes_mcap"].endswith("x (16 + 8)")
    assert projected["total"] == sum(v for k, v in projected.items() if k != "total")
    assert out["within_budget"] is True


@pytest.mark.slow
def test_collect_bench_reports_both_backends_and_the_learner(capsys):
    pytest.importorskip("ray")
    small = ["trainer.attempts_per_batch=4", "perception.crop_size=32", "recording.mode=off"]
    # one worker on each backend (two workers on both: tests/training/test_train_smoke.py; mp's in the README run)
    args = ["collect", "--json", "--workers", "1", "--backend", "mp,ray", "--attempts", "8", "--updates", "3"]
    out = _bench(capsys, [*args, *small])
    ray = pytest.importorskip("ray")
    assert not ray.is_initialized()  # the local Ray each collector started is stopped with it
    assert set(out["collect"]) == {"mp", "ray"} and all(set(r) == {"1"} for r in out["collect"].values())
    assert all(r > 0 for per in out["collect"].values() for r in per.values())
    assert out["speedup"]["mp"]["1"] == out["speedup"]["ray"]["1"] == 1.0
    assert out["attempts_per_batch"] == 4 and out["updates_per_batch"] == 4
    expected = out["learner_updates_per_s"] * 4 / 4
    assert abs(out["learner_attempts_per_s"] - expected) <= 0.1 + 0.01 * expected


def test_collect_bench_rejects_a_bad_backend_list(capsys):
    assert main(["collect", "--backend", "mp,spark"]) == 2
    assert "mp,spark" in capsys.readouterr().err


def test_part_timer_charges_each_part_its_own_time_only():
    """A part called inside another is charged to itself: the parts add up to the wall time, none counted twice."""
    import time
    from types import SimpleNamespace

    from pharmapick.bench.parts import PartTimer

    ns = SimpleNamespace()
    ns.inner = lambda: time.sleep(0.02)
    ns.outer = lambda: [ns.inner() for _ in range(2)]
    originals = (ns.inner, ns.outer)
    timer = PartTimer()
    with timer.patched({"outer": (ns, "outer"), "inner": (ns, "inner")}):
        t = time.perf_counter()
        ns.outer()
        wall = time.perf_counter() - t
    assert timer.calls["outer"] == 1 and timer.calls["inner"] == 2
    assert timer.seconds["inner"] >= 0.04 and timer.seconds["outer"] < 0.01
    assert sum(timer.seconds.values()) == pytest.approx(wall, abs=1e-2)  # the block's own code aside
    assert (ns.inner, ns.outer) == originals  # restored after the block
    ms = timer.per_attempt_ms(2, wall)
    assert ms["total"] == pytest.approx(ms["inner"] + ms["outer"] + ms["glue"], abs=1e-2)


def test_physics_bench_compares_the_schedules_on_the_same_scenes(capsys):
    out = _bench(capsys, ["physics", "--json", "--scenes", "6", "--scene", "clutter"])
    assert out["scenes"] == 6 and 0.0 <= out["agreement"] <= 1.0
    assert out["disagreements"] == len(out["listed"]) <= 6
    assert sum(out["reference"]["reasons"].values()) == sum(out["now"]["reasons"].values()) == 6
    # The reference settles clutter for its whole 150 steps; today's stops once the packs are at rest.
    assert out["now"]["steps_per_attempt"] < out["reference"]["steps_per_attempt"]
    assert out["steps_ratio"] < 1.0


def test_physics_bench_reports_each_archetype_of_the_generated_stock(capsys):
    tote_cup = ["--contact-radius", "0.06", "--bellows-deg", "25"]
    out = _bench(capsys, ["physics", "--json", "--scenes", "8", "--catalogue", "generated", *tote_cup])
    centre = out["now"]["centre_grasps"]
    assert sum(row["attempts"] for row in centre.values()) == 4  # the even scenes: grasps at the face's centre
    assert set(centre) <= {"blister", "bottle", "multipack", "sachet", "small", "tube"}
    for row in centre.values():
        assert row["success_rate"] == pytest.approx(row["reasons"].get("success", 0) / row["attempts"], abs=5e-4)
    assert out["contact_radius"] == 0.06 and out["catalogue"] == "generated" and out["bellows_deg"] == 25.0


def test_collect_bench_times_each_part_of_an_attempt(capsys):
    tiny = ["trainer.attempts_per_batch=4", "perception.crop_size=32", "env.randomization.calibration=truth"]
    out = _bench(
        capsys,
        ["collect", "--json", "--workers", "1", "--backend", "mp", "--attempts", "8", "--updates", "2"]
        + ["--parts", *tiny],
    )
    parts = out["parts_ms_per_attempt"]
    for key in ("physics", "render", "detection", "candidates", "policy", "glue", "total"):
        assert key in parts
    assert parts["physics"] > 0 and parts["render"] > 0 and parts["detection"] > 0 and parts["policy"] > 0
    named = sum(v for k, v in parts.items() if k not in ("total", "attempts_per_s_timed"))
    assert named == pytest.approx(parts["total"], abs=0.05)


def test_codes_bench_reads_the_printed_codes(capsys):
    out = _bench(capsys, ["codes", "--json", "--scene", "multi_drug", "--episodes", "2"])
    assert out["packs_read"] == 8
    assert out["misreads"] == 0 and out["scanner_misreads"] == 0  # a no-read may happen; a wrong code may not
    assert out["read_rate"] >= 0.75 and out["scanner_rate"] >= 0.75
    assert out["cached_windows"] == 0  # the same view read again decodes nothing


def test_calibration_bench_reports_the_error_over_cells(capsys):
    argv = ["calibration", "--json", "--scene", "multi_drug", "--cells", "2", "--against-legacy", "--pictures"]
    out = _bench(capsys, argv)
    assert out["failed"] == 0 and out["views_min"] == 6 and out["method"]["fit"] == "joint"
    assert 0 < out["told_mm_mean_max"][0] <= out["told_mm_mean_max"][1]  # the calibration and the pick's vibration
    assert out["position_mm_mean_max"][1] <= 1.5 and out["rotation_deg_mean_max"][1] <= 0.1
    assert out["legacy"]["method"]["views"] == "legacy" and out["s_ratio_to_legacy"] > 0


@pytest.mark.slow
def test_deploy_bench_times_both_runtimes_on_the_same_frames(capsys):
    out = _bench(capsys, ["deploy", "--json", "--frames", "3", "--repeats", "2", "--warmup", "1"])
    assert out["image"] == "256x256" and out["frames"] == 3 and out["threads"] == 1
    for runtime in ("torch", "onnxruntime"):
        r = out[runtime]
        assert r["calls"] == 6 and 0 < r["p50_ms"] <= r["p95_ms"]
        assert {"perception_p50_ms", "policy_p50_ms", "mapping_p50_ms"} <= set(r)
    assert out["same_choice"] == 3 and out["faster"] in ("torch", "onnxruntime")


def test_identity_bench_scores_the_pack_perception_chooses(capsys):
    """Separated packs of the generated catalogue, exact boxes: every chosen pack is of the requested SKU, none
    expired, and each request's perception status is counted."""
    argv = ["identity", "--json", "--scene", "multi_drug", "--requests", "4", "--detector", "oracle"]
    out = _bench(capsys, [*argv, "--randomization", "none", "--seed", "3"])
    assert out["requests"] == 4 and sum(out["reasons"].values()) == 4
    assert out["chosen"] >= 3 and out["chosen_right_sku"] == 1.0 and out["chosen_expired"] == 0
    assert out["uncovered_requests"] == 4 and out["code_unread_uncovered"] <= 0.25
    assert out["wrong_sku_chosen"] == [] and out["perception_ms"] > 0


@pytest.mark.slow
def test_serve_bench_answers_every_kind_of_request_without_5xx(capsys):
    """A real server subprocess under 4 clients for 2 s (~20 s with its start and 2 rendered frames)."""
    out = _bench(capsys, ["serve", "--json", "--clients", "4", "--seconds", "2", "--frames", "2"])
    assert out["requests"] == sum(out["by_status"].values()) > 0
    assert out["server_errors"] == 0 and out["broken_connections"] == 0
    assert set(out["by_kind"]["good"]) <= {"200", "503"} and out["good_200"] > 0
    assert set(out["by_kind"].get("bad", {})) <= {"422", "503"}
    assert set(out["by_kind"].get("bomb", {})) <= {"413", "503"}
    done, total = map(int, out["good_same_choice"].split("/"))
    assert done == total == out["good_200"]
    assert out["good_p99_ms"] >= out["good_p50_ms"] > 0
    assert 0 < out["server_rss_start_mb"] <= out["server_peak_rss_mb"] < 1536


def test_serve_bench_rejects_shares_without_good_requests(capsys):
    assert main(["serve", "--bad", "0.5", "--bombs", "0.5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "leave under 0.1 of good requests" in err[0]
