"""``evaluate ... faults=...``: the faults counted per kind, the unfaulted attempts' success, and each attempt's faults
in the MCAP's outcome message."""

import json

from pharmapick.analysis.evaluate import main
from pharmapick.recording.reader import read_episodes


def test_evaluate_counts_each_fault_and_records_it_in_the_mcap(tiny_run, tmp_path, capsys):
    out = tmp_path / "eval"
    faults = ["faults=standard", "env.faults.load_cell_drift=1.0", "env.faults.vacuum_lost=1.0"]
    assert main([f"checkpoint={tiny_run}", "episodes=4", "seed=900", f"out={out}", *faults]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["faults"] == "standard"
    seen = report["faults_seen"]
    drift, vacuum = seen["load_cell_drift"], seen["vacuum_lost"]
    assert drift["detected"] == drift["injected"] >= 1  # every attempt that ran weighed on a tared load cell
    assert vacuum["failed"] <= vacuum["injected"] and report["reasons"].get("wrong_drug", 0) == 0
    episodes = list(read_episodes(out / "episodes.mcap", images=False))
    assert len(episodes) == 4
    recorded = sum("load_cell_drift" in ep.outcome.get("faults_injected", []) for ep in episodes)
    assert recorded == drift["injected"]
    for ep in episodes:
        assert set(ep.outcome.get("faults", [])) <= set(ep.outcome.get("faults_injected", []))
        if ep.outcome["reason"] == "vacuum_lost":
            assert "vacuum_lost" in ep.outcome["faults"] and not ep.outcome["success"]
