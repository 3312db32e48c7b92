"""An existing Ray cluster (``ray start --head`` on this machine, as users start one): train.py's collection joins it
(``collector.ray_address``) and a Hydra sweep runs its jobs on it (``hydra/launcher=ray_cluster``).

The fixture stops the cluster with ``ray stop``, which stops every Ray process of this user on the machine."""

from __future__ import annotations

import os
import secrets
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from train_helpers import run_cli

from pharmapick.training.checkpoint import load_checkpoint

pytest.importorskip("ray")
RAY = str(Path(sys.executable).with_name("ray"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster():
    """A two-CPU head node with token authentication (Ray's default); clients get RAY_AUTH_MODE=token and the
    cluster's token in RAY_AUTH_TOKEN."""
    if shutil.which(RAY) is None:
        pytest.skip("the ray command is not installed")
    import ray

    if ray.is_initialized():  # a local Ray left in this process would die with `ray stop`, and take pytest with it
        ray.shutdown()
    port = _free_port()
    # `ray start` needs a token to exist (only ray.init() makes ~/.ray/auth_token): a fresh one for this cluster.
    auth = {"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(32)}
    env = {**os.environ, **auth}
    start = [RAY, "start", "--head", f"--port={port}", "--num-cpus=2", "--include-dashboard=false"]
    start += ["--object-store-memory=200000000"]  # not 30% of RAM in /dev/shm
    subprocess.run([*start, "--disable-usage-stats"], check=True, capture_output=True, env=env, timeout=120)
    os.environ.update(auth)  # for the train.py subprocesses
    try:
        yield f"127.0.0.1:{port}"
    finally:
        for key in auth:
            del os.environ[key]
        subprocess.run([RAY, "stop"], capture_output=True, env=env, timeout=120)


@pytest.mark.slow
def test_collection_joins_an_existing_cluster(tmp_path, tiny, cluster):
    run_dir = tmp_path / "joined"
    args = ["collector.backend=ray", "collector.workers=2", f"collector.ray_address={cluster}"]
    run_cli([*tiny, *args, f"hydra.run.dir={run_dir}"])  # its own process: Ray joins a cluster once per process
    assert load_checkpoint(run_dir)[1]["step"] == 32


@pytest.mark.slow
def test_sweep_runs_on_the_cluster(tmp_path, tiny, cluster):
    sweep = tmp_path / "sweep"
    launcher = ["hydra/launcher=ray_cluster", f"hydra.launcher.ray.init.address={cluster}"]
    run_cli(["-m", *launcher, "seed=0,1", f"hydra.sweep.dir={sweep}", "hydra.sweep.subdir=s${seed}", *tiny])
    for s in (0, 1):
        assert load_checkpoint(sweep / f"s{s}")[1]["step"] == 32
    assert (sweep / "multirun.yaml").is_file()
