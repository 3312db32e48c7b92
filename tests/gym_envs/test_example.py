"""The README's Gymnasium example (docs/examples/gymnasium_sac.py) runs end to end, in miniature."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_sb3_example_trains_and_reports_success_rates():
    cmd = [sys.executable, str(ROOT / "docs/examples/gymnasium_sac.py"), "--attempts", "24", "--learning-starts", "8"]
    cmd += ["--eval-episodes", "4", "perception.crop_size=32"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}  # this checkout's pharmapick, whatever is installed
    out = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["env"] == "pharmapick/PharmacyPick-v0" and result["eval_episodes"] == 4
    assert result["eval_seed"] == 1_000_000 and result["sac_attempts"] == 24  # the config's trainer.eval_seed
    for policy in ("random", "scripted_centre", "sac"):
        assert result[policy] in (0.0, 0.25, 0.5, 0.75, 1.0), policy
