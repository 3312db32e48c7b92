"""The checkpoint format: torchrl.checkpoint archives, one replay buffer per run, no pickle, one-line errors."""

import pickle
import random
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.checkpoint import Checkpoint, GlobalRNGState
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer

from pharmapick.training import checkpoint as ckpt
from pharmapick.training.replay import buffer_state, load_buffer_state

ROW = 4 * 32 * 32 * 2  # bytes of one stored float16 crop
RUN = {"algo": "self_ddpg", "scene": "multi_drug", "robot": "gantry"}


def _buffer(capacity: int = 64) -> TensorDictReplayBuffer:
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(capacity),
        sampler=RandomSampler(),
        batch_size=8,
        generator=torch.Generator().manual_seed(7),
    )


def _fill(buffer: TensorDictReplayBuffer, n: int, seed: int = 0) -> None:
    g = torch.Generator().manual_seed(seed)
    for _ in range(n // 4):
        rows = {
            "observation": torch.rand(4, 4, 32, 32, generator=g).half(),
            "action": torch.rand(4, 2, generator=g),
            ("next", "reward"): torch.randint(0, 2, (4, 1), generator=g).float() * 2 - 1,
            ("next", "done"): torch.ones(4, 1, dtype=torch.bool),
        }
        buffer.extend(TensorDict(rows, batch_size=[4]))


def _agent_state() -> dict:
    """What ``agent.state_dict()`` looks like: tensors, ints, strings, floats, None and optimiser states."""
    net = torch.nn.Sequential(torch.nn.Linear(8, 16), torch.nn.ReLU(), torch.nn.Linear(16, 2))
    opt = torch.optim.Adam(net.parameters(), lr=3e-4)
    net(torch.ones(4, 8)).sum().backward()
    opt.step()
    noise = {"_sigma": torch.tensor(0.2, dtype=torch.float64), "last_distance": torch.tensor(float("nan"))}
    return {
        "algo": "self_ddpg",
        "loss": net.state_dict(),
        "noise": noise,
        "optimizers": {"actor": opt.state_dict()},
        "num_updates": 7,
        "extra": {"refine": 0.25, "note": None},
    }


def _save(root: Path, step: int, buffer=None, best=None, keep=3, agent=None) -> Path:
    progress = {"counters": {"attempts": step}, "logger_step": step, "buffer_len": len(buffer) if buffer else 0}
    replay = buffer_state(buffer) if buffer is not None else None
    meta = {"run": RUN, "config": {"seed": 0}}
    return ckpt.save_checkpoint(root, step, agent or _agent_state(), progress, meta, replay, keep, best)


def _assert_same(a, b, where="state"):
    assert type(a) is type(b), where
    if isinstance(a, torch.Tensor):
        assert a.dtype == b.dtype and torch.equal(a.nan_to_num(7.0), b.nan_to_num(7.0)), where
    elif isinstance(a, dict):
        assert list(a) == list(b), where
        for k in a:
            _assert_same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{where}[{i}]")
    else:
        assert a == b, where


def test_layout_one_replay_and_keep_plus_best(tmp_path):
    root, buffer = tmp_path / "checkpoints", _buffer()
    for step, best in ((8, 0.5), (16, None), (24, None), (32, None)):
        _fill(buffer, 8, seed=step)
        _save(root, step, buffer, best=best, keep=2)
    steps = [f"step-{s:012d}.torchrl" for s in (8, 24, 32)]  # keep=2 newest, plus the best (step 8)
    assert sorted(p.name for p in root.iterdir()) == ["best", "last", "replay-000000000032.torchrl", *steps]
    assert root.joinpath("last").readlink().name == steps[2] and root.joinpath("best").readlink().name == steps[0]
    for name in steps:  # step checkpoints (best included) hold the agent, never the buffer
        assert set(Checkpoint.manifest(root / name)["components"]) == {"agent", "progress", "rng"}
    # the replay holds the 32 filled rows, not the 64 preallocated ones
    replay_bytes = (root / "replay-000000000032.torchrl").stat().st_size
    assert 32 * ROW < replay_bytes < 32 * ROW + 16_000
    assert max((root / name).stat().st_size for name in steps) < 60_000  # agent, counters, RNG
    _, meta, d = ckpt.load_checkpoint(tmp_path)  # the run directory resolves to checkpoints/last
    assert d.name == steps[2] and meta["step"] == 32 and meta["run"] == RUN and meta["pharmapick_format"] == 2
    assert ckpt.load_checkpoint(root / "best")[1][ckpt.BEST_KEY] == 0.5


def test_keep_one_never_prunes_what_last_names(tmp_path):
    root = tmp_path / "checkpoints"
    for step in (8, 16, 24):
        _save(root, step, keep=1)
        assert ckpt.load_checkpoint(root / "last")[0]["counters"] == {"attempts": step}
    assert sorted(p.name for p in root.iterdir()) == ["last", "step-000000000024.torchrl"]


def test_state_round_trip_is_exact(tmp_path):
    agent = _agent_state()
    _save(tmp_path / "checkpoints", 16, agent=agent)
    state, _, _ = ckpt.load_checkpoint(tmp_path)
    _assert_same(agent, state["agent"])
    assert state["counters"] == {"attempts": 16} and state["logger_step"] == 16 and state["buffer_len"] == 0


def test_replay_buffer_resumes_exactly(tmp_path):
    buffer = _buffer(capacity=64)
    _fill(buffer, 100)  # wrapped: slots 0..35 hold rows 64..99
    for _ in range(3):
        buffer.sample()
    d = _save(tmp_path / "checkpoints", 100, buffer)
    fresh = _buffer(capacity=64)
    load_buffer_state(fresh, ckpt.load_replay(d))
    assert len(fresh) == 64 and fresh.writer.state_dict() == {"_cursor": 36, "_write_count": 100}
    assert (fresh.storage[:64] == buffer.storage[:64]).all()
    for step in range(4):
        a, b = buffer.sample(), fresh.sample()
        assert torch.equal(a["index"], b["index"]) and (a == b).all(), step
        _fill(buffer, 4, seed=step + 1)
        _fill(fresh, 4, seed=step + 1)
    assert fresh.writer.state_dict() == {"_cursor": 52, "_write_count": 116}


def test_loading_uses_no_pickle(tmp_path, monkeypatch):
    buffer = _buffer()
    _fill(buffer, 16)
    _save(tmp_path / "checkpoints", 16, buffer)
    for archive in (tmp_path / "checkpoints").glob("*.torchrl"):
        names = zipfile.ZipFile(archive).namelist()
        assert names and all(n.endswith((".json", ".memmap")) for n in names), names

    def refuse(*args, **kwargs):
        raise AssertionError("a checkpoint was unpickled")

    for module, name in ((pickle, "load"), (pickle, "loads"), (torch, "load")):
        monkeypatch.setattr(module, name, refuse)
    state, _, d = ckpt.load_checkpoint(tmp_path)
    load_buffer_state(_buffer(), ckpt.load_replay(d))
    ckpt.restore_rng(d)
    assert state["agent"]["num_updates"] == 7


def test_global_rng_is_restored(tmp_path):
    d = _save(tmp_path / "checkpoints", 8)
    expected = (torch.rand(3), np.random.rand(3), random.random())
    torch.manual_seed(123), np.random.seed(123), random.seed(123)
    ckpt.restore_rng(d)
    assert torch.equal(torch.rand(3), expected[0]) and np.array_equal(np.random.rand(3), expected[1])
    assert random.random() == expected[2]


def test_a_failed_save_leaves_last_and_its_replay(tmp_path, monkeypatch):
    root, buffer = tmp_path / "checkpoints", _buffer()
    _fill(buffer, 8)
    _save(root, 8, buffer)
    _fill(buffer, 8, seed=1)

    def crash(self):
        raise OSError("disk full")

    with monkeypatch.context() as m:
        m.setattr(GlobalRNGState, "state_dict", crash)  # fails after replay-16 is written
        with pytest.raises(OSError):
            _save(root, 16, buffer)
    assert ckpt.resolve(root / "last").name == "step-000000000008.torchrl"
    assert len(ckpt.load_replay(ckpt.resolve(root / "last"))["_storage"]["rows"]["action"]) == 8
    assert not [p.name for p in root.iterdir() if p.name.startswith(".")]  # no staging leftovers
    (root / ".step-000000000016.torchrl.stage-0123").mkdir()  # what a killed save leaves
    (root / ".last.tmp-0123").symlink_to("step-000000000016.torchrl")
    _save(root, 24, buffer)  # the next save clears the orphaned replay-16 and the leftovers
    assert sorted(p.name for p in root.iterdir()) == [
        "last",
        "replay-000000000024.torchrl",
        "step-000000000008.torchrl",
        "step-000000000024.torchrl",
    ]


def test_resuming_an_older_checkpoint_drops_the_abandoned_future(tmp_path):
    root = tmp_path / "checkpoints"
    for step, best in ((8, 0.5), (16, None), (24, 0.75)):
        _save(root, step, best=best)
    _save(root, 16)  # as when resume=.../step-000000000008 trains on in the same run directory
    assert sorted(p.name for p in root.iterdir()) == [
        "best",
        "last",
        "step-000000000008.torchrl",
        "step-000000000016.torchrl",
    ]
    assert root.joinpath("best").readlink().name == "step-000000000008.torchrl"


def _error(path) -> str:
    with pytest.raises(ckpt.CheckpointError) as info:
        ckpt.load_checkpoint(path)
    message = str(info.value)
    assert "\n" not in message
    return message


def test_bad_checkpoints_are_one_line_errors(tmp_path):
    assert "does not exist" in _error(tmp_path / "nowhere")
    agent = _agent_state()
    d = _save(tmp_path / "run" / "checkpoints", 8, agent=agent)
    data = d.read_bytes()
    flipped = bytearray(data)
    flipped[data.index(agent["loss"]["0.weight"].numpy().tobytes()) + 5] ^= 0xFF  # one bit in a stored weight
    d.write_bytes(bytes(flipped))
    assert "corrupt or truncated (BadZipFile: Bad CRC-32" in _error(tmp_path / "run")
    d.write_bytes(data[:1000])
    assert "corrupt or truncated" in _error(tmp_path / "run")
    old = tmp_path / "old" / "checkpoints" / "last"  # format 1: torch.save'd state.pt + meta.json
    old.mkdir(parents=True)
    (old / "state.pt").write_bytes(b"PK")
    (old / "meta.json").write_text("{}")
    assert "older pharmapick format" in _error(tmp_path / "old")
    with pytest.raises(ckpt.CheckpointError, match="trained with robot='gantry' but this run has robot='panda'"):
        ckpt.check_compatible({"run": RUN}, algo="self_ddpg", scene="multi_drug", robot="panda")
