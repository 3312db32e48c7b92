"""Typed training configuration: the schema Hydra composes ``conf/`` onto (stored in Hydra's ConfigStore).

Groups (``conf/<group>/<option>.yaml``): ``algo`` (ddpg | td3 | sac | self_ddpg | self_ddpg_paper; each algorithm's own
config dataclass is stored as the ConfigStore node ``schema/algo/<name>``, see :mod:`pharmapick.agents.algos`), ``env``
(the scene), ``robot`` (gantry | panda), ``noise`` (default | none | gaussian | ou | adaptive_param; package
``algo.noise``), ``detector`` (oracle | depth | learned; package ``perception.detector``), ``randomization`` (none |
standard | shifted; package ``env.randomization``), ``faults`` (none | standard; package ``env.faults``), ``logger``
(csv | tensorboard | wandb) and ``experiment`` (e.g. paper). Every field is documented where it is declared; the
agent, scene, grasp-criteria and perception fields reuse the library dataclasses, so a config value means exactly
what the code does with it. Each field also declares what it allows, once, where it is declared
(:func:`pharmapick.validation.setting`); :meth:`TrainConfig.constraints` holds the rules between groups. train.py
checks the composed config against both before a run directory exists (:mod:`pharmapick.training.command_line`).
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore

from pharmapick.agents import ALGORITHMS, AlgoConfig
from pharmapick.agents.networks import min_crop_side
from pharmapick.devices import DEVICES, resolve_device
from pharmapick.perception.config import PerceptionConfig
from pharmapick.recording.writer import MODES as RECORDER_MODES
from pharmapick.sim.catalogue import Catalogue
from pharmapick.sim.cell.config import SEGMENTATION_MODES, CellConfig
from pharmapick.sim.outcomes import GraspCriteria
from pharmapick.sim.randomization import PRESETS, RandomizationConfig
from pharmapick.sim.robots import ROBOTS
from pharmapick.sim.scenes import SceneConfig
from pharmapick.sim.stock import CatalogueConfig, make_catalogue
from pharmapick.validation import Violation, setting

LOGGER_PACKAGES: dict[str, str | None] = {"csv": None, "tensorboard": "tensorboard", "wandb": "wandb"}
"""The TorchRL loggers ``run_outputs.make_logger`` builds (``torchrl.record.loggers.get_logger`` names) and the package
each imports (torchrl checks for it); both are dependencies of pharmapick, so only a partial install lacks them."""
LOGGER_BACKENDS: tuple[str, ...] = tuple(LOGGER_PACKAGES)
WANDB_MODES: tuple[str, ...] = ("offline", "online", "disabled")
"""``wandb.init`` modes."""
RECORDING_MODES: tuple[str, ...] = (*RECORDER_MODES, "off")
"""The recorder's modes (:data:`pharmapick.recording.writer.MODES`) plus ``off``: no ``episodes.mcap``."""


@dataclass
class EnvConfig(CellConfig):
    """The simulated pick station (group ``env`` picks the scene): the cell's options (:class:`CellConfig`: camera,
    physics, table, randomization, codes) and what is picked in it."""

    scene: SceneConfig = field(default_factory=SceneConfig)
    """Which drugs, how many boxes, pose ranges, layout and target choice."""
    criteria: GraspCriteria = field(default_factory=GraspCriteria)
    """Success = lifted >= min_lift, tilt <= max_tilt_deg, force >= min_force; plus the cup's strength."""
    catalogue: list | None = None
    """Drug catalogue as a list of {name, size_mm, mass_g, color, label_color}; None: the built-in 10 drugs."""
    segmentation: str = setting("auto", choices=("auto", *SEGMENTATION_MODES))
    """The observation's instance segmentation: geometric | render | none, or auto: geometric for the detector that
    reads it (oracle), none otherwise (the task then segments only the requested packs' surroundings for its
    occlusion check: ~1 ms less per attempt)."""

    def cell(self, segmentation: str) -> CellConfig:
        """The cell's options with ``segmentation`` resolved (:func:`segmentation_mode`)."""
        return replace(self, segmentation=segmentation)

    def constraints(self) -> Iterator[Violation]:
        """An explicit catalogue list is valid (what the scene asks of the run's catalogue: TrainConfig's check)."""
        if self.catalogue is None:
            return
        try:
            Catalogue.from_config(self.catalogue)
        except ValueError as err:
            yield Violation("catalogue", f"<{len(self.catalogue or [])} drugs>", str(err))


@dataclass
class RobotConfig:
    """The picking robot (group ``robot``)."""

    name: str = setting("gantry", choices=lambda: tuple(ROBOTS))
    """gantry (Cartesian x/y/z/yaw suction picker, the fastest) | panda (robosuite's Panda, its joints as
    IK-driven servos: the paper's arm)."""


@dataclass
class TrainerConfig:
    """The outer loop (the paper's algorithm box)."""

    total_attempts: int = setting(2000, ge=1)
    """Grasp attempts to train for (one attempt = one episode = one env step). Paper protocol: 20000."""
    attempts_per_batch: int = setting(16, ge=1)
    """Attempts collected per collector iteration."""
    warmup_attempts: int = setting(160, ge=0)
    """Initial attempts with uniformly random actions before the policy acts."""
    updates_per_batch: int = setting(4, ge=1)
    """Gradient updates after each collected batch (update-to-data ratio = this / attempts_per_batch)."""
    batch_size: int = setting(64, ge=1)
    """Replay samples per gradient update."""
    eval_every: int = setting(500, ge=0)
    """Evaluate every this many attempts (and at the end); 0 disables periodic evaluation."""
    eval_episodes: int = setting(50, ge=1)
    """Evaluation attempts, each on its own fixed evaluation seed."""
    eval_seed: int = setting(1_000_000, ge=0)
    """First evaluation seed; evaluation scenes never overlap training ones."""
    eval_workers: int = setting(0, ge=0)
    """Processes that run the evaluation episodes, started once per run (0: the training process runs them). Each
    episode is fixed by its seed, so the results are the same; the collection workers idle during an evaluation, and
    these use the cores they leave (:mod:`pharmapick.training.eval_workers`)."""
    checkpoint_every: int = setting(500, ge=0)
    """Save checkpoints/step-XXXXXXXXXXXX.torchrl every this many attempts (and at the end); 0: with evaluations."""
    threads: int = setting(1, ge=1)
    """torch intra-op threads in the learner process."""
    device: str = setting("auto", choices=DEVICES)
    """Where the learner's networks and updates run: auto (cuda when torch sees a GPU, else cpu), cpu or cuda (an
    error where there is none). The simulator and perception stay on the CPU: collection workers act with the same
    policy built on the CPU, which receives the learned weights after each batch; in-process evaluations run the
    networks on this device, evaluation workers (``eval_workers``) on the CPU."""
    progress: bool = True
    """Show a tqdm progress bar."""

    def constraints(self) -> Iterator[Violation]:
        """cuda only where torch sees a GPU."""
        if self.device == "cuda":
            try:
                resolve_device(self.device)
            except ValueError:
                yield Violation("device", self.device, "torch sees no CUDA device here; use cpu or auto")


COLLECTOR_BACKENDS: tuple[str, ...] = ("mp", "ray")
"""mp: TorchRL ``Collector`` in-process (one worker) or ``MultiSyncCollector`` processes; ray: ``RayCollector``."""


@dataclass
class CollectorConfig:
    """Data collection: where the env workers run (``backend``) and how many (``workers``)."""

    workers: Any = setting("auto", ge=1, integer=True, also=("auto",))
    """Environment workers, or ``auto``: one per usable core, at most 8, and a divisor of ``trainer.attempts_per_batch``
    (:func:`worker_count`; written to the run's config.yaml as a number, and a resumed run keeps its checkpoint's).
    Each has its own env seed, and its own exploration-noise, torch and numpy streams from (seed, worker index)
    (:mod:`pharmapick.seeding`), so a run is reproduced with the same count; one mp worker runs in the training
    process. With a Ray cluster (``ray_address``) set the count: auto counts this machine's cores."""
    backend: str = setting("mp", choices=COLLECTOR_BACKENDS)
    """mp: processes on this machine (TorchRL ``MultiSyncCollector``; in-process for one worker); ray: one Ray actor
    per worker (TorchRL ``RayCollector``), on a local Ray started here or the cluster at ``ray_address``."""
    ray_address: str | None = None
    """ray: the cluster to join (``host:port`` of ``ray start --head``, or ``auto``: the one this machine runs or
    ``RAY_ADDRESS`` names); None starts a local Ray in this process and stops it at the end."""
    ray_timeout_s: float = setting(30.0, gt=0)
    """ray: seconds the head at ``ray_address`` has to accept a connection before a one-line error."""
    ray_cpus_per_worker: float = setting(1.0, gt=0)
    """ray: CPUs each worker actor reserves (the cluster needs workers x this many free)."""
    overlap: bool = True
    """Worker processes (workers >= 2) and Ray actors collect the next batch while the training process learns on
    this one, acting with the weights of one batch earlier (:mod:`pharmapick.training.collection`); false: they wait.
    In-process collection (one mp worker) never overlaps."""


def segmentation_mode(cfg: TrainConfig) -> str:
    """``env.segmentation`` as the task's mode: ``auto`` is geometric for the oracle detector, none otherwise."""
    if cfg.env.segmentation != "auto":
        return cfg.env.segmentation
    return "geometric" if cfg.perception.detector.name == "oracle" else "none"


AUTO_WORKERS_MAX = 8
"""``collector.workers=auto`` starts at most this many workers (past ~8 the learner is the limit: docs/scaling.md)."""


def usable_cores() -> int:
    """Cores this process may use: its CPU affinity (what SLURM and ``taskset`` set), lowered to a cgroup v2 CPU quota
    where one is set (``docker --cpus``, Kubernetes limits), rounded down, at least 1."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    try:
        quota, period = Path("/sys/fs/cgroup/cpu.max").read_text().split()[:2]
        if quota != "max":
            cores = min(cores, max(1, int(quota) // int(period)))
    except (OSError, ValueError):
        pass
    return max(1, cores)


def worker_count(cfg: TrainConfig) -> int:
    """``collector.workers`` as a number. ``auto``: the most workers, up to :func:`usable_cores` and
    :data:`AUTO_WORKERS_MAX`, that divide ``trainer.attempts_per_batch`` (each worker collects an equal share of a
    batch, so the batch and the update-to-data ratio stay what the config says on every machine)."""
    workers = cfg.collector.workers
    if workers != "auto":
        return int(workers)
    most = min(usable_cores(), AUTO_WORKERS_MAX)
    return max(n for n in range(1, most + 1) if cfg.trainer.attempts_per_batch % n == 0)


@dataclass
class BufferConfig:
    """Replay buffer (TorchRL ``TensorDictReplayBuffer``)."""

    capacity: int = setting(20_000, ge=1)
    """Transitions kept (a 4x32x32 crop is stored as float16: 8 kB, so 20000 take 164 MB)."""
    memmap: bool = False
    """Store on disk (LazyMemmapStorage under the run directory) instead of RAM."""
    save_with_checkpoint: bool = True
    """Write the replay buffer with each save (only the one of ``last`` is kept; needed for an exact resume)."""


@dataclass
class LoggerConfig:
    """Metrics logger (group ``logger``): TorchRL's CSV, TensorBoard or W&B logger."""

    backend: str = setting("csv", choices=LOGGER_BACKENDS)
    """csv | tensorboard | wandb (wandb runs offline unless wandb_mode says otherwise)."""
    project: str = "pharmapick"
    """Project name (wandb)."""
    wandb_mode: str = setting("offline", choices=WANDB_MODES)
    """wandb mode: offline | online | disabled."""


@dataclass
class RecordingConfig:
    """Episode logging to ``episodes.mcap`` (Foxglove schemas)."""

    mode: str = setting("every_n", choices=RECORDING_MODES)
    """all | every_n | eval_only | off."""
    every: int = setting(10, ge=1)
    """every_n: record one training episode in this many (evaluation episodes are always recorded)."""
    image_format: str = setting("jpeg", choices=("jpeg", "png"))
    """How the RGB frames are stored: jpeg (quality 90, ~4x smaller) or png (lossless: ``python -m pharmapick.deploy
    replay`` then plans on exactly the frames the policy saw)."""


@dataclass
class CheckpointConfig:
    """Checkpoint retention."""

    keep: int = setting(3, ge=1)
    """Keep this many step checkpoints (plus the best; ``last`` is the newest)."""


def benchmark_tiers() -> tuple[str, ...]:
    """The benchmark tiers shipped in ``conf/experiment/benchmark/`` (the values of ``benchmark.tier``), sorted."""
    from pharmapick.resources import config_dir

    return tuple(sorted(p.stem for p in (config_dir() / "experiment" / "benchmark").glob("*.yaml")))


@dataclass
class BenchmarkConfig:
    """A benchmark tier's fixed protocol (``experiment=benchmark/<tier>``, :mod:`pharmapick.benchmark`): after
    training, the final checkpoint is evaluated on ``fresh_episodes`` scenes from ``fresh_seed`` on, never used in
    training nor in the periodic evaluations, into ``RUN/eval_fresh/result.json``. ``tier`` null: a plain run."""

    tier: str | None = setting(None, choices=benchmark_tiers)
    """The tier's name (set by its experiment file; null: not a benchmark run, no fresh evaluation)."""
    fresh_episodes: int = setting(400, ge=1)
    """Fresh evaluation attempts per run (400: a Wilson lower bound of 0.990 at 1.00, 0.924 at 0.95)."""
    fresh_seed: int = setting(7_000_000, ge=0)
    """First fresh evaluation seed (each tier its own range; training, periodic and fresh scenes never overlap)."""
    fresh_split: str | None = setting(None, choices=("train", "heldout", "all"))
    """The catalogue split the fresh evaluation draws from (null: the training run's; heldout: SKUs never seen)."""
    fresh_randomization: str | None = setting(None, choices=PRESETS)
    """The fresh evaluation's randomization preset (null: the run's; shifted: sensing never trained on)."""
    threshold: float = setting(0.9, gt=0, le=1)
    """The success a run's periodic evaluations must reach for the report's "attempts to threshold"."""


@dataclass
class TrainConfig:
    """Everything ``python train.py`` reads."""

    seed: int = setting(0, ge=0)
    """One seed drives everything (env, perception, networks, noise, replay sampling)."""
    algo: AlgoConfig = field(default_factory=AlgoConfig)
    """The algorithm (group ``algo``): typed by the chosen algorithm's config dataclass (``schema/algo/<name>``)."""
    env: EnvConfig = field(default_factory=EnvConfig)
    catalogue: CatalogueConfig = field(default_factory=CatalogueConfig)
    """Which drugs exist (group ``catalogue``: paper | generated); a scene's ``env.catalogue`` list replaces it."""
    robot: RobotConfig = field(default_factory=RobotConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    """Candidate regions and action mapping; the ``detector`` group fills ``perception.detector``."""
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    buffer: BufferConfig = field(default_factory=BufferConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    benchmark: BenchmarkConfig = field(default_factory=BenchmarkConfig)
    """The benchmark protocol (``experiment=benchmark/<tier>``); its defaults leave a run as it was."""
    resume: str | None = setting(None, path="exists")
    """A checkpoint (or a run directory: its checkpoints/last) to resume from; a run directory that
    already holds checkpoints/last is resumed automatically."""

    def constraints(self) -> Iterator[Violation]:
        """What ties the groups together: a replay batch fits the buffer, the crop fits the camera and the networks
        fit the crop, the oracle detector gets its segmentation. Values only: what needs I/O (a Ray cluster that
        answers, a checkpoint that reads) is :func:`pharmapick.training.command_line.preflight`'s."""
        t, p, e = self.trainer, self.perception, self.env
        if t.batch_size > self.buffer.capacity:
            yield Violation("trainer.batch_size", t.batch_size, f"must be <= buffer.capacity ({self.buffer.capacity})")
        side = min(e.camera_width, e.camera_height)
        if p.crop_size > side:
            camera = f"{e.camera_width}x{e.camera_height}"
            yield Violation("perception.crop_size", p.crop_size, f"must fit the camera: <= {side} ({camera})")
        need = min_crop_side(self.algo.network) * p.crop_pool
        if p.crop_size < need:
            yield Violation(
                "perception.crop_size",
                p.crop_size,
                f"must be >= {need}: crop_pool {p.crop_pool} x network.input_pool {self.algo.network.input_pool} x "
                f"2^{len(self.algo.network.conv_channels)} conv pools",
            )
        c = self.collector
        if c.workers != "auto" and c.backend == "ray" and t.attempts_per_batch % c.workers:
            yield Violation(
                "trainer.attempts_per_batch",
                t.attempts_per_batch,
                f"must be a multiple of collector.workers ({c.workers}) with collector.backend=ray",
            )
        if c.ray_address is not None and c.backend != "ray":
            yield Violation("collector.ray_address", c.ray_address, "needs collector.backend=ray")
        if c.backend == "ray" and importlib.util.find_spec("ray") is None:
            yield Violation("collector.backend", c.backend, "needs Ray: pip install -e '.[ray]'")
        if p.detector.name == "oracle" and e.segmentation == "none":
            yield Violation("env.segmentation", e.segmentation, "the oracle detector needs geometric or render")
        if e.codes is True and not run_catalogue(self).coded:  # the task's own check, before anything is written
            yield Violation("env.codes", e.codes, "needs a catalogue whose drugs all have a GTIN and lots (generated)")
        yield from self._catalogue_fits()

    def _catalogue_fits(self) -> Iterator[Violation]:
        """The run's catalogue (:func:`run_catalogue`) builds and holds what the scene asks for."""
        if self.env.catalogue is not None and any(True for _ in self.env.constraints()):
            return  # the explicit list's own problem is reported under env.catalogue
        try:
            catalogue = run_catalogue(self)
        except ValueError as err:
            yield Violation("catalogue", self.catalogue.source, str(err))
            return
        yield from (v.under("env.scene") for v in self.env.scene.fits(catalogue))


def run_catalogue(cfg: TrainConfig) -> Catalogue:
    """The drugs the run's scenes are drawn from: the scene's explicit ``env.catalogue`` list, else ``catalogue``."""
    return make_catalogue(cfg.catalogue, cfg.env.catalogue)


RANDOMIZATION_PRESETS = PRESETS
"""The options of the ``randomization`` group (:data:`pharmapick.sim.randomization.PRESETS`)."""


def randomization_preset(name: str) -> RandomizationConfig:
    """The ``randomization`` group's option ``name`` as a config (read from ``conf/randomization/``)."""
    from omegaconf import OmegaConf

    from pharmapick.resources import config_dir

    if name not in RANDOMIZATION_PRESETS:
        raise ValueError(f"unknown randomization {name!r}; valid: {', '.join(RANDOMIZATION_PRESETS)}")
    node = OmegaConf.merge(
        OmegaConf.structured(RandomizationConfig), OmegaConf.load(config_dir() / "randomization" / f"{name}.yaml")
    )
    return RandomizationConfig.from_any(OmegaConf.to_container(node))


def register_configs() -> None:
    """Store the schema in Hydra's ConfigStore (conf/config.yaml lists it first in its defaults)."""
    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig)
    for name, cls in ALGORITHMS.items():
        cs.store(group="schema/algo", name=name, node=cls.config_class)


def compose_dictconfig(overrides: Sequence[str] = (), conf_dir: str | os.PathLike | None = None):
    """train.py's composed DictConfig from ``conf/`` (the installed or the checkout's copy) with these overrides,
    through Hydra's compose API: no run directory, no validation beyond the schema's types (see ``validation``)."""
    from hydra import compose, initialize_config_dir

    from pharmapick.resources import config_dir

    register_configs()
    with initialize_config_dir(config_dir=str(conf_dir or config_dir()), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


def compose_config(overrides: Sequence[str] = (), conf_dir: str | os.PathLike | None = None) -> TrainConfig:
    """:func:`compose_dictconfig` as the typed :class:`TrainConfig`."""
    from omegaconf import OmegaConf

    return OmegaConf.to_object(compose_dictconfig(overrides, conf_dir))
