"""Named factories the training script is assembled from (TorchRL sota-implementations style)."""

from __future__ import annotations

import copy
import os
from dataclasses import asdict
from functools import partial

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.data import Composite, LazyMemmapStorage, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers import RandomSampler
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.utils import ExplorationType

from pharmapick.agents import Agent, AlgoConfig, make_agent, make_candidate_selector
from pharmapick.agents.candidate_choice import CriticRefinement, TargetNetworkPolicy
from pharmapick.envs.pick_env import make_env
from pharmapick.envs.stack import make_perception_env
from pharmapick.perception.selection import apply_selection
from pharmapick.seeding import enter_worker, run_streams
from pharmapick.training.batches import CollectedBatches, behaviour_policy
from pharmapick.training.config import TrainConfig
from pharmapick.validation import require_valid

# What the learner needs from a transition; everything else (images, candidates) stays out of the buffer.
REPLAY_KEYS = ["observation", "action", ("next", "reward"), ("next", "done"), ("next", "terminated")]

WORKER_ONLY_KEYS = [
    "segmentation",  # read by the oracle detector in the worker; int64, 0.5 MB per attempt
    "target_face",  # read by the action mapping in the worker
    *(("next", k) for k in ("rgb", "depth", "segmentation", "target_face")),  # the terminal frame: never read
]
"""Keys of a collected step that the training process never reads (the recorder reads the root ``rgb`` and
``depth``); 1.6 of the 2.2 MB per attempt at 256 x 256."""


def trainer_view(batch: TensorDictBase) -> TensorDictBase:
    """A collected batch without :data:`WORKER_ONLY_KEYS`: what a remote worker ships to the training process."""
    return batch.exclude(*WORKER_ONLY_KEYS)


def make_pick_env(
    cfg: TrainConfig, seed: int, selection: str | None = None, evaluation: bool = False
) -> TransformedEnv:
    """Simulation + perception transforms for one training worker, or for evaluation (all candidates kept)."""
    e = cfg.env
    base = make_env(
        asdict(e.scene),
        cfg.robot.name,
        seed=seed,
        catalogue=e.catalogue,
        camera_width=e.camera_width,
        camera_height=e.camera_height,
        segmentation=e.segmentation,
        **asdict(e.criteria),
    )
    pcfg = copy.deepcopy(cfg.perception)
    if selection is not None:
        pcfg.selection = selection
    return make_perception_env(seed=seed, perception=pcfg, base_env=base, with_candidates=evaluation)


def _env_factory(cfg: TrainConfig, seed: int, start_episode: int = 0, worker: int | None = None) -> EnvBase:
    """One worker's env; a worker process (``worker`` given) first enters its own random streams."""
    torch.set_num_threads(1)
    if worker is not None:
        enter_worker(cfg.seed, worker, start_episode)
    env = make_pick_env(cfg, seed)
    env.base_env.task.episode_index = start_episode  # a resumed run continues the episode sequence
    return env


def agent_config(cfg: TrainConfig) -> AlgoConfig:
    """The algo group (the algorithm's config, with the noise group in it); the noise seeded from the run seed."""
    agent_cfg = copy.deepcopy(cfg.algo)
    if agent_cfg.noise.seed is None:
        agent_cfg.noise.seed = run_streams(cfg.seed).noise
    return agent_cfg


def make_training_agent(cfg: TrainConfig, env: EnvBase) -> Agent:
    """The configured algorithm on the env's specs."""
    obs_key = cfg.algo.network.observation_key
    obs_spec = Composite({obs_key: env.observation_spec[obs_key]})
    return make_agent(agent_config(cfg), obs_spec, env.action_spec)


def make_eval_policy(agent: Agent) -> TensorDictModuleBase:
    """Inference policy: score every candidate by Q(c, mu(c)), act in the best one, clean actor (no noise), then
    optionally refine the action with the critic (``algo.refine_samples``); with the target (Polyak-averaged)
    networks where ``algo.eval_networks`` resolves to ``target``."""
    parts = [make_candidate_selector(agent), _ChosenCandidateBox(), agent.actor]
    if agent.cfg.refine_samples > 0:
        parts.append(CriticRefinement(agent, agent.cfg.refine_samples, agent.cfg.refine_sigma))
    policy = TensorDictSequential(*parts)
    return TargetNetworkPolicy(policy, agent) if agent.eval_networks == "target" else policy


class _ChosenCandidateBox(TensorDictModuleBase):
    """After critic-argmax selection, make the chosen crop the acted-on candidate (``candidate_box`` is what the
    action mapping reads), via perception's own :func:`~pharmapick.perception.selection.apply_selection`."""

    in_keys = ["candidates", "candidate_boxes", "candidate_index"]
    out_keys = ["observation", "candidate_box", "candidate_index"]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        return apply_selection(td, td.get("candidate_index"))


class BackendUnavailable(RuntimeError):
    """The collection backend cannot host the workers (e.g. no Ray cluster at ``collector.ray_address``)."""


def worker_env_factories(cfg: TrainConfig, resume_attempts: int = 0, env_seeds: list[int] | None = None) -> list:
    """One env factory per collection worker: worker i gets env seed ``env_seeds[i]`` (default: the run's ``env``
    stream i, :func:`pharmapick.seeding.run_streams`), its own noise/torch/numpy streams
    (:func:`pharmapick.seeding.enter_worker`), and continues the episode sequence of a resumed run."""
    n = cfg.collector.workers
    env_seeds = [run_streams(cfg.seed).env(i) for i in range(n)] if env_seeds is None else env_seeds
    return [partial(_env_factory, cfg, s, resume_attempts // n, i) for i, s in enumerate(env_seeds)]


def make_collector(cfg: TrainConfig, policy, resume_attempts: int = 0, env_seeds: list[int] | None = None):
    """The ``collector.backend``'s collector: TorchRL ``Collector`` (one in-process mp worker),
    ``MultiSyncCollector`` (``collector.workers`` processes) or ``RayCollector`` (one Ray actor per worker)."""
    t = cfg.trainer
    remaining = max(t.total_attempts - resume_attempts, 0)
    warmup = max(t.warmup_attempts - resume_attempts, 0)
    kwargs = dict(
        frames_per_batch=t.attempts_per_batch,  # one frame = one env step = one grasp attempt
        total_frames=remaining,
        init_random_frames=warmup or None,
        exploration_type=ExplorationType.RANDOM,
        auto_register_policy_transforms=True,  # InitTracker: parameter noise resamples at episode starts
    )
    # Every backend hands the training process the same keys (on Ray the actors drop the rest before sending).
    postproc = dict(postproc=trainer_view)
    require_valid(cfg.collector, "collector")
    c = cfg.collector
    if c.backend == "ray":
        from pharmapick.training.ray_backend import RayUnavailable, make_ray_collector  # ray is an optional extra

        kwargs["init_random_frames"] = warmup
        fns = worker_env_factories(cfg, resume_attempts, env_seeds)
        ray_options = dict(address=c.ray_address, timeout_s=c.ray_timeout_s, cpus_per_worker=c.ray_cpus_per_worker)
        ray_options["worker_postproc"] = trainer_view  # each actor drops what the trainer never reads
        try:
            return make_ray_collector(fns, policy, **ray_options, **kwargs)
        except RayUnavailable as err:
            raise BackendUnavailable(str(err)) from None
    if c.workers == 1 and env_seeds is None:
        # In-process: the training process's own streams, exactly as a run without workers draws them.
        env_fn = partial(_env_factory, cfg, run_streams(cfg.seed).env(0), resume_attempts)
        return Collector(env_fn, policy, **kwargs, **postproc)
    # Workers receive the policy's parameters through shared memory; the default file-descriptor strategy
    # fails for them here ("unable to resize file ... (22)"), the file_system strategy works.
    torch.multiprocessing.set_sharing_strategy("file_system")
    return MultiSyncCollector(worker_env_factories(cfg, resume_attempts, env_seeds), policy, **kwargs, **postproc)


def make_batches(cfg: TrainConfig, policy, resume_attempts: int = 0) -> CollectedBatches:
    """The collector of :func:`make_collector` and the batches train.py learns from: overlapped with learning for
    worker processes and Ray actors when ``collector.overlap`` (see :mod:`pharmapick.training.batches`)."""
    c = cfg.collector
    overlapped = c.overlap and (c.backend == "ray" or c.workers > 1)
    behaviour = behaviour_policy(policy) if overlapped else None
    collector = make_collector(cfg, behaviour if overlapped else policy, resume_attempts)
    return CollectedBatches(collector, policy, behaviour)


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
