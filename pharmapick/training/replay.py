"""The replay format: what a transition keeps in the experience pool, the buffer, what a replay sample becomes for
the losses, and the buffer's state in a checkpoint."""

from __future__ import annotations

import os

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers import RandomSampler

from pharmapick.training.config import TrainConfig

__all__ = ["REPLAY_KEYS", "buffer_state", "learner_batch", "load_buffer_state", "make_replay_buffer", "replay_record"]

# What the learner needs from a transition; everything else (images, candidates) stays out of the buffer.
REPLAY_KEYS = ["observation", "action", ("next", "reward"), ("next", "done"), ("next", "terminated")]


def make_replay_buffer(cfg: TrainConfig, run_dir: str, seed: int) -> TensorDictReplayBuffer:
    """Uniform replay over the last ``buffer.capacity`` transitions."""
    b = cfg.buffer
    if b.memmap:
        storage = LazyMemmapStorage(b.capacity, scratch_dir=os.path.join(run_dir, "replay_buffer"))
    else:
        storage = LazyTensorStorage(b.capacity)
    generator = torch.Generator().manual_seed(seed)
    return TensorDictReplayBuffer(
        storage=storage, sampler=RandomSampler(), batch_size=cfg.trainer.batch_size, generator=generator
    )


def replay_record(batch: TensorDictBase) -> TensorDictBase:
    """A copy of the keys the losses read (flattened over workers and time), without the terminal observation.

    Every episode terminates after one attempt (T = 1), so the losses multiply the next-state value by
    (1 - done) = 0: storing the terminal crop would double the buffer for nothing (see :func:`learner_batch`).
    """
    flat = batch.reshape(-1).select(*REPLAY_KEYS).clone()
    # terminated, not done: a truncated transition (done, not terminated) bootstraps from its next observation.
    if not bool(flat["next", "terminated"].all()):
        raise RuntimeError("replay_record assumes one-step episodes; store ('next', 'observation') for T > 1")
    # Crops are RGB in [0, 1] and heights of a few cm: float16 keeps ~3 significant digits at half the memory.
    flat["observation"] = flat["observation"].to(torch.float16)
    return flat


def learner_batch(sample: TensorDictBase) -> TensorDictBase:
    """A replay sample as the losses read it: float32 crops (channels-last), and ``("next", "observation")`` filled
    with a placeholder of the right shape, one zero crop expanded over the batch (no memory).

    Every stored transition is terminal (:func:`replay_record`), so each loss multiplies the next-state value by
    (1 - done) = 0. TorchRL's ``TD3Loss`` and ``SACLoss`` still run their target networks on the next observation;
    on this placeholder the crop encoder encodes one crop instead of the batch
    (:class:`~pharmapick.agents.networks.CropEncoder`), so those passes cost little. Do not clone the result: a
    clone materialises the expanded placeholder. Raises if a transition is not terminal (its next observation
    would matter)."""
    if not bool(sample["next", "terminated"].all()):
        raise RuntimeError("learner_batch needs terminal transitions only (T = 1): a next observation would be lost")
    obs = sample["observation"]
    if obs.dim() == 4:
        # The float16 -> float32 copy lays the crops out channels-last as it goes: the encoder's 1x1 convs want that
        # layout (CropEncoder), and would otherwise make a second copy of the batch on every encoding.
        obs = obs.to(torch.float32, memory_format=torch.channels_last)
    else:
        obs = obs.to(torch.float32)
    sample["observation"] = obs
    sample["next", "observation"] = obs.new_zeros(()).expand_as(obs)
    return sample


def buffer_state(buffer) -> dict | None:
    """``buffer.state_dict()`` (writer cursor, sampler, generator, ...) with the storage cut to its filled rows,
    in storage order: the preallocated capacity is never written. None for an empty buffer."""
    n = len(buffer)
    if not n:
        return None
    state = buffer.state_dict()
    state["_storage"] = {"rows": buffer.storage[:n].to_dict(), "len": n}
    return state


def load_buffer_state(buffer, state: dict) -> None:
    """Inverse of :func:`buffer_state` on a freshly built, empty buffer of the same capacity."""
    if len(buffer):
        raise ValueError(f"load_buffer_state needs an empty buffer, this one holds {len(buffer)} transitions")
    rows = state["_storage"]
    buffer.extend(TensorDict(rows["rows"], batch_size=[rows["len"]]))  # slots 0..n-1, in storage order
    # The storage now holds the rows: hand its own state back, the rest of the buffer's state comes from the save.
    buffer.load_state_dict({**state, "_storage": buffer.storage.state_dict()})
