"""Every command of the README's code blocks, run as written (slow tier), in order, in a scratch directory that holds
the repository's ``train.py`` and ``conf/``, a copy of ``docs/`` and the test's own ``.venv``; ``outputs/`` starts
empty, so each line runs on what the lines above it made, as on a fresh clone.

What the test changes, and nothing else (the README's "Commands as written" paragraph says the same):

* sizes: training lines get :data:`SHRINK_TRAIN` (and one in-process collection worker, but for the main job
  and the lines that set ``collector.*``: they keep their worker processes), evaluations and benches their small
  sizes (:data:`SHRINK`), a sweep its first seed (``seed=0,1,2`` -> ``seed=0``; two where its jobs run at once),
  ``benchmark run --dry-run`` (its tier trains 3,000 attempts per job; a tiny job of the tier is trained for
  ``publish`` instead);
* placeholders: ``F`` (a frame ``deploy frames`` wrote), ``DRUG`` and ``SKU`` (its requested drug in
  ``frames.json``), ``outputs/multirun/DATE/TIME`` (the sweep above), ``outputs/pack_coded`` (a pack of the coded
  tote run above, with frames of it, as docs/deploy.md makes them);
* ``pharmapick-serve`` listens on a free port and is stopped after ``/health`` answers.

A line fails on a non-zero exit, a traceback in its output or colour codes in it (its output is a pipe); the line
for a GPU (``trainer.device=cuda``) must instead end in one line naming CUDA when this machine has none. The lines
run in two chains at once (:func:`in_chain`): those that make or read a run, and those that stand alone."""

import json
import os
import re
import shlex
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
from test_readme_commands import readme_commands

ROOT = Path(__file__).resolve().parents[1]
VENV = Path(sys.executable).parent.parent

SHRINK_TRAIN = [
    "trainer.total_attempts=32",
    "trainer.attempts_per_batch=16",
    "trainer.warmup_attempts=16",
    "trainer.batch_size=16",
    "trainer.eval_every=32",
    "trainer.eval_episodes=2",
    "benchmark.fresh_episodes=2",
]
"""Appended to every training line (the run's sizes only; the line's own groups and options stay)."""

SHRINK = {
    "pharmapick.evaluate": ["episodes=2"],
    "pharmapick.analysis.diagnose": ["episodes=2"],
    "pharmapick.analysis.robustness": ["--episodes", "2", "--rows", "clean", "shifted"],
    "pharmapick.deploy frames": ["--count", "2"],
    "pharmapick.bench env": ["--attempts", "4", "--warmup", "1"],
    "pharmapick.bench collect": ["--attempts", "8", "--updates", "2"],
    "pharmapick.bench learner": ["--workers", "1", "--updates", "2", "--collect-attempts", "8", "--attempts", "0"],
    "pharmapick.bench detector": ["--images", "2", "--warmup", "1"],
    "pharmapick.bench deploy": ["--frames", "2", "--repeats", "2", "--warmup", "1"],
    "pharmapick.benchmark run": ["--dry-run"],
}
"""Appended by command (a ``key=`` or ``--option`` the line sets is replaced, not repeated)."""


def _key(word: str) -> str | None:
    if word.startswith("--"):
        return word
    return word.split("=", 1)[0] if "=" in word else None


def shrunk(words: list[str]) -> list[str]:
    """A README command with the sizes above in place of its own."""
    if words[0] == "train.py":
        if "--help" in words or "trainer.device=cuda" in words:
            return words
        extra = SHRINK_TRAIN
        if len(words) > 1 and not any(w.startswith("collector.") for w in words):
            extra = [*extra, "collector.workers=1"]  # in-process collection, but for the main job and Ray's line
        if "-m" in words:  # a sweep: its seeds cut to the first (two where the jobs run at once)
            keep = 2 if "hydra/launcher=joblib" in words else 1
            words = [f"seed={','.join(w[5:].split(',')[:keep])}" if w.startswith("seed=") else w for w in words]
    else:
        name = " ".join(words[1:3])
        extra = SHRINK.get(name, SHRINK.get(words[1], []))
    keys = {_key(w) for w in extra} - {None}
    out, i = [], 0
    while i < len(words):
        if _key(words[i]) in keys:  # the line's own size: dropped, an --option with its values
            option, i = words[i].startswith("--"), i + 1
            while option and i < len(words) and not words[i].startswith("-") and "=" not in words[i]:
                i += 1
            continue
        out.append(words[i])
        i += 1
    return out + extra


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _newest(pattern: str, root: Path) -> Path:
    found = sorted(root.glob(pattern), key=lambda p: p.stat().st_mtime)
    assert found, f"nothing made {pattern} in {root}"
    return found[-1]


class Scratch:
    """The scratch checkout: runs commands in it, fills the README's placeholders from what earlier lines made."""

    def __init__(self, root: Path) -> None:
        self.root = root
        for name, target in ((".venv", VENV), ("train.py", ROOT / "train.py"), ("conf", ROOT / "conf")):
            (root / name).symlink_to(target)
        shutil.copytree(ROOT / "docs", root / "docs")
        self.env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}
        self.times: list[tuple[str, float]] = []

    def fill(self, words: list[str]) -> list[str]:
        text = shlex.join(words)
        if "outputs/multirun/DATE/TIME" in text:
            sweep = _newest("outputs/multirun/*/*", self.root)
            text = text.replace("outputs/multirun/DATE/TIME", str(sweep.relative_to(self.root)))
        if "F_" in text:
            frames = "outputs/frames_coded" if "F_hires.png" in text else "outputs/frames"
            listing = json.loads((self.root / frames / "frames.json").read_text())
            text = re.sub(r"\bF_", f"{frames}/frame_0000_", text)
            text = re.sub(r"\b(DRUG|SKU)\b", shlex.quote(listing[0]["drug"]), text)
        return shlex.split(text)

    def run(self, words: list[str], expect_ok: bool = True) -> subprocess.CompletedProcess:
        cmd = [str(self.root / ".venv/bin/python"), *words]
        t = time.perf_counter()
        r = subprocess.run(cmd, cwd=self.root, env=self.env, capture_output=True, text=True, timeout=900)
        self.times.append((shlex.join(words)[:110], time.perf_counter() - t))
        said = r.stdout[-3000:] + r.stderr[-3000:]
        if expect_ok:
            assert r.returncode == 0, f"README: python {shlex.join(words)} exited {r.returncode}:\n{said}"
            assert "Traceback (most recent call last)" not in r.stderr, f"README: python {shlex.join(words)}:\n{said}"
            assert "\x1b[" not in r.stdout + r.stderr, f"README: python {shlex.join(words)}: colour codes in a pipe"
        return r

    def coded_pack(self) -> None:
        """docs/deploy.md's coded stock: a pack of the coded tote run above, and frames of it."""
        run = _newest("outputs/train/*/*_tote_s0", self.root)
        self.run(["-m", "pharmapick.deploy", "pack", "--checkpoint", str(run), "--out", "outputs/pack_coded"])
        self.run(
            ["-m", "pharmapick.deploy", "frames", "--pack", "outputs/pack_coded", "--out", "outputs/frames_coded"]
            + ["--count", "1", "--seed", "9000001"]
        )

    def tiny_benchmark_job(self) -> None:
        """One job of the paper tier, trained tiny, where ``benchmark run`` puts it (``publish`` needs one)."""
        self.run(
            ["train.py", "-m", "experiment=benchmark/paper", "algo=ddpg", "seed=0", *SHRINK_TRAIN]
            + ["hydra.sweep.dir=outputs/benchmark/paper", "hydra.sweep.subdir=ddpg_s0"]
        )

    def serve(self, words: list[str]) -> None:
        port = _free_port()
        words = [w for w in words if w not in ("--port", "8000")] + ["--port", str(port)]
        cmd = [str(self.root / ".venv/bin/python"), *words]
        proc = subprocess.Popen(cmd, cwd=self.root, env=self.env, stderr=subprocess.PIPE, text=True)
        try:
            line = proc.stderr.readline()
            assert f"serving on http://127.0.0.1:{port}" in line, line
            for _ in range(100):
                try:
                    with urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=5) as r:
                        assert json.loads(r.read())["status"] == "ok"
                    return
                except OSError:
                    time.sleep(0.2)
            raise AssertionError("pharmapick-serve did not answer /health")
        finally:
            proc.terminate()
            proc.wait(timeout=30)


def in_chain(words: list[str], chain: str) -> bool:
    """The ``runs`` chain: the lines that make or read a run (``mine``, the sweeps, the coded tote); ``standalone``:
    the others. The two chains run at once on two test workers."""
    text = " ".join(words)
    makes = words[0] == "train.py" and ("-m" in words or "env=tote" in words or "experiment=tote" in words)
    reads = any(r in text for r in ("outputs/train/mine", "DATE/TIME", "pack_coded"))
    return (makes or reads) == (chain == "runs")


@pytest.mark.slow
@pytest.mark.parametrize("chain", ["runs", "standalone"])
def test_every_readme_command_runs_as_written(tmp_path, chain):
    scratch = Scratch(tmp_path)
    made_benchmark_job = False
    for words in readme_commands(with_scripts=True):
        if not in_chain(words, chain):
            continue
        if words[0] == "pharmapick-serve":
            scratch.serve(["-c", "from pharmapick.deploy.server import main; import sys; sys.exit(main())"] + words[1:])
            continue
        if "outputs/pack_coded" in words and not (tmp_path / "outputs/pack_coded").exists():
            scratch.coded_pack()
        if words[:3] == ["-m", "pharmapick.benchmark", "publish"] and not made_benchmark_job:
            scratch.tiny_benchmark_job()
            made_benchmark_job = True
        words = shrunk(scratch.fill(words))
        if "trainer.device=cuda" in words and not _has_cuda():
            r = scratch.run(words, expect_ok=False)
            assert r.returncode == 2 and "CUDA" in r.stderr and "Traceback" not in r.stderr, r.stderr[-2000:]
            continue
        scratch.run(words)
        if words[:2] == ["train.py", "-m"]:  # each job of the sweep a complete run
            sweep = _newest("outputs/multirun/*/*", tmp_path)
            jobs = [p for p in sweep.iterdir() if p.is_dir() and not p.name.startswith(".")]
            expected = 4 if "algo=ddpg,td3,sac,self_ddpg" in words else 2
            assert len(jobs) == expected and all((j / "checkpoints" / "last").is_file() for j in jobs), jobs
    print("\n".join(f"{s:7.1f} s  {c}" for c, s in scratch.times))


def _has_cuda() -> bool:
    import torch

    return torch.cuda.is_available()
