"""The benchmark: tier protocols, the run command, the fresh evaluation after training, publishing and the report's
statistics (on runs trained here and on results whose numbers are known)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from train_helpers import TINY, run_cli

from pharmapick.benchmark import __main__ as cli
from pharmapick.benchmark import protocol, report
from pharmapick.stats import iqm
from pharmapick.training.config import compose_config
from pharmapick.validation import require_valid


def test_every_tier_composes_valid_and_each_has_its_own_fresh_seeds():
    seeds = {}
    for name in protocol.tier_names():
        cfg = protocol.compose_tier(name, ["algo=td3"])
        require_valid(cfg)
        assert cfg.benchmark.tier == name and cfg.collector.workers == 1
        seeds[name] = cfg.benchmark.fresh_seed
        # fresh scenes never overlap the periodic evaluation's
        assert cfg.benchmark.fresh_seed >= cfg.trainer.eval_seed + cfg.trainer.eval_episodes
    assert {"paper", "realistic", "small_packs", "tote_heldout"} <= set(seeds)
    assert len(set(seeds.values())) == len(seeds)
    paper = protocol.compose_tier("paper")
    assert paper.perception.box_channels is False and paper.perception.detector.name == "oracle"
    tote = protocol.compose_tier("tote_heldout")
    assert tote.benchmark.fresh_split == "heldout" and tote.benchmark.fresh_randomization == "shifted"
    assert tote.trainer.total_attempts == 4000 and tote.env.criteria.bellows_deg == 25.0
    assert protocol.tier_problem("paper") is None


def test_a_plain_run_is_not_a_benchmark_run():
    assert compose_config([]).benchmark.tier is None


def test_the_ablations_change_one_part_of_self_ddpg_each():
    base = compose_config(["algo=self_ddpg"]).algo
    gauss = compose_config(["algo=self_ddpg_gaussian"]).algo
    joint = compose_config(["algo=self_ddpg_joint_encoder"]).algo
    assert (base.name, base.noise.kind, base.actor_encoder_grad) == ("self_ddpg", None, False)  # None: adaptive_param
    assert (gauss.name, gauss.variant, gauss.noise.kind, gauss.actor_encoder_grad) == (
        "self_ddpg",
        "gaussian",
        "gaussian",
        False,
    )
    assert (joint.variant, joint.noise.kind, joint.actor_encoder_grad) == ("joint_encoder", None, True)
    assert compose_config(["algo=self_ddpg_gaussian", "noise=ou"]).algo.noise.kind == "ou"  # the command line wins
    assert compose_config(["algo=ddpg", "noise=default"]).algo.noise.kind is None


def test_run_builds_one_multirun_over_algorithms_and_seeds(capsys):
    assert (
        cli.main(["run", "paper", "--algos", "ddpg,self_ddpg", "--seeds", "3", "--first-seed", "2", "--dry-run"]) == 0
    )
    cmd = capsys.readouterr().out
    for part in ("train.py -m", "experiment=benchmark/paper", "algo=ddpg,self_ddpg", "seed=2,3,4"):
        assert part in cmd
    assert "hydra/launcher=joblib" in cmd and "hydra.launcher.n_jobs=2" in cmd
    assert "${hydra.runtime.choices.algo}_s${seed}" in cmd
    # overrides last, after the options (as the usage line reads), are the run's overrides too; still checked
    assert cli.main(["run", "paper", "--algos", "ddpg", "--dry-run", "logger=tensorboard"]) == 0
    assert capsys.readouterr().out.rstrip().endswith("logger=tensorboard")
    assert cli.main(["run", "paper", "--algos", "ddpg", "--dry-run", "trainer.total_attempts=10"]) == 2
    assert "changes what tier paper measures" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "nope"], "unknown benchmark tier 'nope'"),
        (["run", "paper", "--algos", "dqn"], "unknown algorithm 'dqn'"),
        (["run", "paper", "trainer.total_attempts=10"], "changes what tier paper measures"),
        (["run", "paper", "env=clutter"], "changes what tier paper measures"),
        (["run", "paper", "algo.tau=0.5"], "changes what tier paper measures"),
        (["run", "paper", "noise=ou"], "changes what tier paper measures"),
        (["run", "paper", "--seeds", "0"], "--seeds must be >= 1"),
        (["run", "paper", "--launcher", "mpi"], "--launcher 'mpi'"),
        (["report", "--runs", "/nonexistent/runs"], "holds no published benchmark runs"),
    ],
)
def test_bad_benchmark_commands_are_one_line_errors(argv, message, capsys):
    assert cli.main([*argv, *(["--dry-run"] if argv[0] == "run" else [])]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err


def test_a_tier_run_ends_with_its_fresh_evaluation_and_publishes_without_checkpoints(tmp_path, tiny_run):
    run = tmp_path / "out" / "small_packs" / "self_ddpg_s0"
    shutil.copytree(tiny_run, run)  # the session's tiny run stands for the tier's training (the checkpoint is read)
    args = ["experiment=benchmark/small_packs", *TINY, "benchmark.fresh_episodes=4"]
    cfg = compose_config(args)
    fresh = protocol.fresh_evaluation(cfg, run, "self_ddpg", train_wall_s=12.5)
    assert fresh["episodes"] == 4 and fresh["first_seed"] == 7_200_000 and "checkpoints" in fresh["checkpoint"]
    record = json.loads((run / "benchmark.json").read_text())
    assert record["tier"] == "small_packs" and record["entry"] == "self_ddpg" and record["train_wall_s"] == 12.5
    assert record["protocol"]["total_attempts"] == 32 and record["protocol"]["fresh_seed"] == 7_200_000
    assert record["protocol"]["scene"] == "small_packs" and record["fresh_success_rate"] == fresh["success_rate"]
    stamp = (run / "eval_fresh" / "result.json").stat().st_mtime_ns
    protocol.fresh_evaluation(cfg, run, "self_ddpg", train_wall_s=0.1)  # a finished job launched again
    assert (run / "eval_fresh" / "result.json").stat().st_mtime_ns == stamp
    assert json.loads((run / "benchmark.json").read_text())["train_wall_s"] == 12.5
    # another protocol's fresh result is moved aside, not written over
    protocol.fresh_evaluation(compose_config([*args, "benchmark.fresh_episodes=2"]), run, "self_ddpg", 1.0)
    assert json.loads((run / "eval_fresh" / "result.json").read_text())["episodes"] == 2
    assert len(list((run / "eval_fresh").glob("result.*.json"))) == 1
    assert json.loads((run / "benchmark.json").read_text())["train_wall_s"] == 12.5  # the training's time stands

    copies = report.publish(tmp_path / "out", tmp_path / "runs")
    assert copies == [tmp_path / "runs" / "small_packs" / "self_ddpg_s0"]
    files = {p.relative_to(copies[0]).as_posix() for p in copies[0].rglob("*") if p.is_file()}
    assert {"benchmark.json", "config.yaml", "eval_fresh/result.json", "scalars/eval/success_rate.csv"} <= files
    assert not any(f.startswith("checkpoints") or f.endswith(".mcap") for f in files)
    loaded = report.load_runs(tmp_path / "runs")["small_packs"][0]
    assert sorted(loaded["curve"]) == [16, 32] and loaded["fresh"]["episodes"] == 2


def _fake_published(root, tier, entry, seed, rate, protocol_changes=None, curve=None, attempts=None, requests=None):
    """A published run whose numbers are chosen (the report's statistics are checked against them)."""
    run = root / tier / f"{entry}_s{seed}"
    (run / "eval_fresh").mkdir(parents=True)
    (run / "scalars" / "eval").mkdir(parents=True)
    proto = {"tier": tier, "threshold": 0.8, "total_attempts": 1000, "fresh_seed": 7_100_000, "fresh_episodes": 400}
    proto |= {"scene": "multi_drug", "catalogue": "paper/train", "detector": "oracle", "randomization": "none"}
    proto |= {"box_channels": False, "eval_every": 500, "eval_episodes": 50, "eval_seed": 1_000_000}
    proto |= protocol_changes or {}
    record = {"tier": tier, "entry": entry, "seed": seed, "protocol": proto, "train_wall_s": 60.0 + seed}
    (run / "benchmark.json").write_text(json.dumps(record))
    k = round(rate * 400)
    fresh = {"episodes": 400, "success_rate": k / 400, "mispicks": 1, "dispensed_mispicks": 0, "caught_mispicks": 1}
    fresh["checkpoint"] = f"step-{attempts or proto['total_attempts']:012d}.torchrl"
    fresh["reasons"] = {"success": k, "tilted": 400 - k}
    fresh["per_drug"] = {"eye_drops_5ml": {"episodes": 400, "successes": k}}
    if requests:  # a work-order tier: (requests, fulfilled)
        fresh["requests"], fresh["fulfilled_rate"] = requests[0], requests[1] / requests[0]
    (run / "eval_fresh" / "result.json").write_text(json.dumps(fresh))
    rows = curve or {500: rate - 0.1, 1000: rate}
    (run / "scalars" / "eval" / "success_rate.csv").write_text("".join(f"{s},{v}\n" for s, v in rows.items()))


def test_the_report_ranks_entries_with_known_numbers(tmp_path):
    runs = tmp_path / "runs"
    strong, weak = [0.95, 0.96, 0.97, 0.98, 0.99], [0.80, 0.81, 0.82, 0.83, 0.90]
    for seed, (s, w) in enumerate(zip(strong, weak, strict=True)):
        _fake_published(runs, "paper", "td3", seed, s, curve={500: 0.85, 1000: s})
        _fake_published(runs, "paper", "ddpg", seed, w, curve={500: 0.5, 1000: 0.79})
    _fake_published(runs, "paper", "ddpg", 9, 0.1, protocol_changes={"total_attempts": 50})  # another budget
    _fake_published(runs, "paper", "td3", 8, 1.0, attempts=1504)  # resumed from a longer run's checkpoints
    summary = report.summarise_tier(report.load_runs(runs)["paper"])
    assert summary["order"] == ["td3", "ddpg"]
    assert sorted((r["dir"].name, why) for r, why in summary["left_out"]) == [
        ("ddpg_s9", "another protocol"),
        ("td3_s8", "trained 1504 attempts"),
    ]
    td3, ddpg = summary["rows"]["td3"], summary["rows"]["ddpg"]
    assert td3["iqm"] == pytest.approx(iqm(np.array(strong))) and ddpg["iqm"] == pytest.approx(iqm(np.array(weak)))
    assert td3["iqm_ci"][0] <= td3["iqm"] <= td3["iqm_ci"][1]
    assert td3["iqm_ci"][0] > ddpg["iqm_ci"][1]
    assert summary["poi"]["ddpg"][0] == 1.0  # every td3 seed beats every ddpg seed
    assert td3["to_threshold"] == [500] * 5 and ddpg["to_threshold"] == [None] * 5
    assert td3["pooled_wilson"][0] < np.mean(strong) < td3["pooled_wilson"][1]
    assert (ddpg["dispensed"], ddpg["caught"]) == (0, 5) and ddpg["reasons"]["tilted"] == sum(
        400 - round(w * 400) for w in weak
    )
    path = report.write_report(runs, tmp_path / "docs")
    text = path.read_text()
    assert "**td3** leads" in text and "apart from every other entry's" in text
    assert "ddpg_s9 (another protocol)" in text and "td3_s8 (trained 1504 attempts)" in text  # listed, left out
    assert (tmp_path / "docs" / "benchmark" / "paper_curves.png").stat().st_size > 1000
    assert "| small_packs | no runs committed |" in text


def test_fewer_than_five_seeds_claim_no_ranking(tmp_path):
    for seed in range(2):
        _fake_published(tmp_path, "paper", "td3", seed, 0.9)
        _fake_published(tmp_path, "paper", "sac", seed, 0.5)
    summary = report.summarise_tier(report.load_runs(tmp_path)["paper"])
    assert "no ranking is claimed" in report._verdict(summary)
    # and no interval that two seeds cannot give: no focus table, no probability of improvement, no aggregate
    _fake_published(tmp_path, "paper", "self_ddpg", 0, 0.7)
    summary = report.summarise_tier(report.load_runs(tmp_path)["paper"])
    assert report.focus_rows(summary) == [] and summary["poi"] == {}
    assert report.aggregate({"paper": summary, "other": summary}) == {}


def test_a_published_run_with_an_override_that_changes_it_is_left_out(tmp_path):
    for seed in range(5):
        _fake_published(tmp_path, "paper", "td3", seed, 0.9)
    (tmp_path / "paper" / "td3_s4" / "overrides.yaml").write_text(
        "- algo=td3\n- seed=4\n- algo.tau=0.5\n- logger=csv\n"
    )
    summary = report.summarise_tier(report.load_runs(tmp_path)["paper"])
    assert [(r["dir"].name, why) for r, why in summary["left_out"]] == [("td3_s4", "overrides algo.tau=0.5")]
    assert summary["rows"]["td3"]["seeds"] == [0, 1, 2, 3]


def test_a_work_order_tier_reports_the_requests_fulfilled_pooled_over_seeds(tmp_path):
    fulfilled = [300, 310, 320, 330, 340]
    for seed, f in enumerate(fulfilled):
        changes = {"scene": "tote", "fresh_randomization": "shifted"}
        _fake_published(tmp_path, "tote_heldout", "self_ddpg", seed, 0.7, changes, requests=(400, f))
    row = report.summarise_tier(report.load_runs(tmp_path)["tote_heldout"])["rows"]["self_ddpg"]
    assert (row["requests"], row["fulfilled"]) == (2000, sum(fulfilled))
    assert row["fulfilled_per_seed"] == [f / 400 for f in fulfilled]
    lo, hi = row["fulfilled_wilson"]
    assert lo < 0.8 < hi and hi - lo == pytest.approx(0.035, abs=0.003)  # 1,600 of 2,000
    text = report.write_report(tmp_path, tmp_path / "docs").read_text()
    assert "| self_ddpg | 2000 | 0.8000 |" in text and "sensing shifted" in text


@pytest.mark.slow
def test_a_benchmark_multirun_on_joblib_trains_and_evaluates_each_job(tmp_path):
    """train.py -m with a tier (what ``benchmark run`` launches), two jobs at once: each job ends with its fresh
    evaluation and benchmark.json, named after its algo option."""
    out = tmp_path / "sweep"
    args = ["-m", "experiment=benchmark/paper", "algo=ddpg,self_ddpg_gaussian", "seed=0", *TINY]
    args += [
        "benchmark.fresh_episodes=3",
        f"hydra.sweep.dir={out}",
        "hydra.sweep.subdir=${hydra.runtime.choices.algo}_s${seed}",
    ]
    args += ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"]
    run_cli(args)
    for entry in ("ddpg", "self_ddpg_gaussian"):
        record = json.loads((out / f"{entry}_s0" / "benchmark.json").read_text())
        assert record["entry"] == entry and record["protocol"]["box_channels"] is False
        assert json.loads((out / f"{entry}_s0" / "eval_fresh" / "result.json").read_text())["episodes"] == 3
    shutil.rmtree(out)


def test_self_ddpg_against_each_entry_says_ahead_behind_or_not_separated(tmp_path):
    for seed in range(5):
        _fake_published(tmp_path, "paper", "self_ddpg", seed, 0.90 + 0.0025 * seed)
        _fake_published(tmp_path, "paper", "td3", seed, 0.95 + 0.0025 * seed)
        _fake_published(tmp_path, "paper", "sac", seed, 0.90 + 0.0025 * (4 - seed))
        _fake_published(tmp_path, "paper", "ddpg", seed, 0.50)
    rows = {r["entry"]: r for r in report.focus_rows(report.summarise_tier(report.load_runs(tmp_path)["paper"]))}
    assert rows["td3"]["verdict"] == "behind" and rows["td3"]["difference"][0] == pytest.approx(-0.05)
    assert rows["td3"]["poi"][0] == 0.0
    assert rows["sac"]["verdict"] == "not separated" and rows["sac"]["poi"][0] == pytest.approx(0.5)
    assert rows["ddpg"]["verdict"] == "ahead" and rows["ddpg"]["poi"][:] == (1.0, 1.0, 1.0)
    text = report.write_report(tmp_path, tmp_path / "docs").read_text()
    assert "self_ddpg against each entry" in text and "| td3 | -0.0500" in text


def test_a_tiers_schedule_is_what_its_runs_do():
    """``benchmark tiers`` prints the attempts a tier trains and when it evaluates, from the training loop's own
    cadence: small_packs asks 500 attempts and trains 512 (whole batches of 16), evaluating after 112, 224, 336, 448
    and 512 (as its published runs did)."""
    from pharmapick.training.progress import schedule

    assert schedule(protocol.compose_tier("small_packs").trainer) == (512, [112, 224, 336, 448, 512])
    assert schedule(protocol.compose_tier("realistic").trainer) == (2000, [512, 1024, 1536, 2000])
