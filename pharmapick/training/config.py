"""Typed training configuration: the schema Hydra composes ``conf/`` onto (stored in Hydra's ConfigStore).

Groups (``conf/<group>/<option>.yaml``): ``algo`` (ddpg | td3 | sac | self_ddpg | self_ddpg_paper; each
algorithm's own config dataclass is stored as the ConfigStore node ``schema/algo/<name>``, see
:mod:`pharmapick.agents.algos`), ``env`` (the scene),
``robot`` (gantry | panda), ``noise`` (default | none | gaussian | ou | adaptive_param; package ``algo.noise``),
``detector`` (oracle | depth; package ``perception.detector``), ``logger`` (csv | tensorboard | wandb) and
``experiment`` (e.g. paper). Every field is documented where it is declared; the agent, scene,
grasp-criteria and perception fields reuse the library dataclasses, so a config value means exactly what the
code does with it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hydra.core.config_store import ConfigStore

from pharmapick.agents import ALGORITHMS, AlgoConfig
from pharmapick.envs.stack import PerceptionConfig
from pharmapick.sim.outcomes import GraspCriteria
from pharmapick.sim.scenes import SceneConfig


@dataclass
class EnvConfig:
    """The simulated pick station (group ``env`` picks the scene)."""

    scene: SceneConfig = field(default_factory=SceneConfig)
    """Which drugs, how many boxes, pose ranges, layout and target choice."""
    criteria: GraspCriteria = field(default_factory=GraspCriteria)
    """Success = lifted >= min_lift, tilt <= max_tilt_deg, force >= min_force; plus the cup's strength."""
    catalogue: list | None = None
    """Drug catalogue as a list of {name, size_mm, mass_g, color, label_color}; None: the built-in 10 drugs."""
    camera_width: int = 256
    """Overhead camera width (pixels; the paper uses 256x256)."""
    camera_height: int = 256
    """Overhead camera height (pixels)."""
    segmentation: str = "geometric"
    """Instance segmentation for the oracle detector and metrics: geometric | render | none."""


@dataclass
class RobotConfig:
    """The picking robot (group ``robot``)."""

    name: str = "gantry"
    """gantry (Cartesian x/y/z/yaw suction picker, fast) | panda (robosuite Panda + OSC, the paper's arm)."""


@dataclass
class TrainerConfig:
    """The outer loop (the paper's algorithm box)."""

    total_attempts: int = 2000
    """Grasp attempts to train for (one attempt = one episode = one env step). Paper protocol: 20000."""
    attempts_per_batch: int = 16
    """Attempts collected per collector iteration."""
    warmup_attempts: int = 160
    """Initial attempts with uniformly random actions before the policy acts."""
    updates_per_batch: int = 4
    """Gradient updates after each collected batch (update-to-data ratio = this / attempts_per_batch)."""
    batch_size: int = 64
    """Replay samples per gradient update."""
    eval_every: int = 500
    """Evaluate every this many attempts (and at the end); 0 disables periodic evaluation."""
    eval_episodes: int = 50
    """Evaluation attempts, each on its own fixed evaluation seed."""
    eval_seed: int = 1_000_000
    """First evaluation seed; evaluation scenes never overlap training ones."""
    checkpoint_every: int = 500
    """Save checkpoints/step-XXXXXXXXXXXX.torchrl every this many attempts (and at the end)."""
    threads: int = 1
    """torch intra-op threads in the learner process."""
    progress: bool = True
    """Show a tqdm progress bar."""


@dataclass
class CollectorConfig:
    """Data collection (TorchRL ``Collector``; ``workers > 1`` uses ``MultiSyncCollector`` processes)."""

    workers: int = 1
    """Environment worker processes; per-worker seeds come from numpy's SeedSequence."""


@dataclass
class BufferConfig:
    """Replay buffer (TorchRL ``TensorDictReplayBuffer``)."""

    capacity: int = 20_000
    """Transitions kept (a 4x32x32 crop is stored as float16: 8 kB, so 20000 take 164 MB)."""
    memmap: bool = False
    """Store on disk (LazyMemmapStorage under the run directory) instead of RAM."""
    save_with_checkpoint: bool = True
    """Write the replay buffer with each save (only the one of ``last`` is kept; needed for an exact resume)."""


@dataclass
class LoggerConfig:
    """Metrics logger (group ``logger``): TorchRL's CSV, TensorBoard or W&B logger."""

    backend: str = "csv"
    """csv | tensorboard | wandb (wandb runs offline unless wandb_mode says otherwise)."""
    project: str = "pharmapick"
    """Project name (wandb)."""
    wandb_mode: str = "offline"
    """wandb mode: offline | online | disabled."""


@dataclass
class RecordingConfig:
    """Episode logging to ``episodes.mcap`` (Foxglove schemas)."""

    mode: str = "every_n"
    """all | every_n | eval_only | off."""
    every: int = 10
    """every_n: record one training episode in this many (evaluation episodes are always recorded)."""


@dataclass
class CheckpointConfig:
    """Checkpoint retention."""

    keep: int = 3
    """Keep this many step checkpoints (plus the best; ``last`` is the newest)."""


@dataclass
class TrainConfig:
    """Everything ``python train.py`` reads."""

    seed: int = 0
    """One seed drives everything (env, perception, networks, noise, replay sampling)."""
    algo: AlgoConfig = field(default_factory=AlgoConfig)
    """The algorithm (group ``algo``): typed by the chosen algorithm's config dataclass (``schema/algo/<name>``)."""
    env: EnvConfig = field(default_factory=EnvConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    """Candidate regions and action mapping; the ``detector`` group fills ``perception.detector``."""
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    buffer: BufferConfig = field(default_factory=BufferConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    resume: str | None = None
    """A checkpoint (or a run directory: its checkpoints/last) to resume from; a run directory that
    already holds checkpoints/last is resumed automatically."""


def register_configs() -> None:
    """Store the schema in Hydra's ConfigStore (conf/config.yaml lists it first in its defaults)."""
    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig)
    for name, cls in ALGORITHMS.items():
        cs.store(group="schema/algo", name=name, node=cls.config_class)
