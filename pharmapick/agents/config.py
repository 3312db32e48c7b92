"""Settings every algorithm shares: :class:`AlgoConfig` (the base of each algorithm's own config, which is the
Hydra ``algo`` group node) and :class:`OptimConfig`. Algorithm-specific fields live in the algorithm's module
(:mod:`pharmapick.agents.algos`), and so do its facts (class attributes of its config: default noise, the noises
it takes, its inference networks), which this module checks a config against. It knows no behaviour: the Agent
registry (:mod:`pharmapick.agents.base`) reads these facts and enters each config class in :data:`ALGO_CONFIGS`."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import ClassVar

from omegaconf import MISSING

from pharmapick.agents.networks import NetworkConfig
from pharmapick.exploration.noise import NOISES, NoiseConfig
from pharmapick.validation import Violation, setting

__all__ = ["ALGO_CONFIGS", "EVAL_NETWORKS", "LOSS_FUNCTIONS", "AlgoConfig", "OptimConfig"]

LOSS_FUNCTIONS: tuple[str, ...] = ("l1", "l2", "smooth_l1")
"""The TD distances TorchRL's losses take (``torchrl.objectives.utils.distance_loss``)."""
EVAL_NETWORKS: tuple[str, ...] = ("online", "target")
"""Networks an agent can act with at inference; each algorithm offers some (``AlgoConfig.eval_network_choices``)."""
ALGO_CONFIGS: dict[str, type[AlgoConfig]] = {}
"""Each registered algorithm's config class by name (entered with its Agent by ``register_algorithm``)."""


@dataclass
class OptimConfig:
    """Adam settings; the paper's defaults."""

    lr_actor: float = setting(1e-3, gt=0)
    """Actor learning rate (paper: 0.001)."""
    lr_critic: float = setting(1e-3, gt=0)
    """Critic learning rate; a shared encoder is stepped by the critic optimiser."""
    betas: tuple[float, float] = setting((0.9, 0.999), ge=0, lt=1, length=2)
    """Adam decay rates (paper: 0.9, 0.999)."""
    eps: float = setting(1e-8, gt=0)
    """Adam numerical-stability term (paper: 1e-8)."""
    weight_decay: float = setting(0.0, ge=0)
    """L2 weight decay for every optimiser."""
    grad_clip: float | None = setting(None, gt=0)
    """Max global grad norm per optimiser step; None disables clipping."""


@dataclass
class AlgoConfig:
    """The learning algorithm (group ``algo``): what every algorithm reads. Each algorithm subclasses it with
    its own fields and its ``name`` (see :mod:`pharmapick.agents.algos`); the ``noise`` group fills ``noise``."""

    # The algorithm's facts (not settings: Hydra never sees them); each algorithm's config class sets its own.
    default_noise: ClassVar[str] = "gaussian"
    """Exploration noise used when ``noise.kind`` is None."""
    noises: ClassVar[tuple[str, ...] | None] = None
    """Noise kinds the algorithm accepts (None: every registered one)."""
    eval_network_choices: ClassVar[tuple[str, ...]] = ("online",)
    """Inference networks it offers; the first is the default (``target``: the Polyak averages)."""

    name: str = MISSING
    """The algorithm: a registered name (ddpg | td3 | sac | self_ddpg)."""
    variant: str = ""
    """Label of a named setting of the algorithm (``algo=self_ddpg_paper`` sets ``paper``: the paper's plain
    RGB-D crops); ``compare`` reports runs per name + variant."""
    network: NetworkConfig = field(default_factory=NetworkConfig)
    """Architecture (shared by all algorithms)."""
    optim: OptimConfig = field(default_factory=OptimConfig)
    """Optimiser settings."""
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    """Exploration noise."""
    gamma: float = setting(0.99, ge=0, le=1)
    """Discount; irrelevant for one-step episodes (terminated=True) but used when T > 1."""
    tau: float = setting(0.005, gt=0, le=1)
    """Soft target-update rate, Eq. 9: theta' <- tau * theta + (1 - tau) * theta'."""
    loss_function: str = setting("l2", choices=LOSS_FUNCTIONS)
    """TD loss: one of :data:`LOSS_FUNCTIONS`."""
    eval_networks: str | None = setting(None, choices=EVAL_NETWORKS)
    """Inference networks: ``online`` (the trained actor and critic) or ``target`` (their Polyak averages, Eq. 9,
    which with one-step episodes never enter the loss and act as a weight EMA); None: the algorithm's default
    (ddpg, self_ddpg: target; td3, sac: online, SAC has no target actor)."""
    refine_samples: int = setting(0, ge=0)
    """Inference only: score mu(s) and this many actions around it, N(mu(s), refine_sigma^2) clipped to [-1, 1],
    with the critic and act on the best (QT-Opt's CEM, one round); 0 acts on mu(s)."""
    refine_sigma: float = setting(0.1, gt=0)
    """Inference only: std of the refinement samples (action units)."""

    def constraints(self) -> Iterator[Violation]:
        """The name is a registered algorithm whose config class this is, and it offers the chosen noise and
        inference networks (its resolvers say why not)."""
        own = ALGO_CONFIGS.get(self.name)
        if own is None:
            yield Violation("name", self.name, f"must be one of {', '.join(sorted(ALGO_CONFIGS))}")
            return
        if not isinstance(self, own):
            mine = type(self).__name__
            yield Violation("name", self.name, f"not the algorithm of a {mine}; choose it with algo={self.name}")
            return
        for key, value, resolve in (
            ("noise.kind", self.noise.kind, own.resolve_noise),
            ("eval_networks", self.eval_networks, own.resolve_eval_networks),
        ):
            try:
                resolve(value)
            except ValueError as err:
                yield Violation(key, value, str(err))

    @classmethod
    def resolve_noise(cls, kind: str | None) -> str:
        """The noise kind (None -> the default); a one-line ValueError for an unknown or impossible one."""
        kind = cls.default_noise if kind is None else kind
        name = cls.name  # the dataclass default: this algorithm's registry name
        if kind not in NOISES:
            raise ValueError(f"unknown noise '{kind}'; valid noises: {', '.join(NOISES)}")
        if cls.noises is not None and kind not in cls.noises:
            raise ValueError(
                f"noise '{kind}' is not valid with algo '{name}': {name} explores through its stochastic "
                f"policy; valid noises for {name}: {', '.join(cls.noises)}"
            )
        return kind

    @classmethod
    def resolve_eval_networks(cls, choice: str | None) -> str:
        """``eval_networks`` (None -> the default); a one-line ValueError for one this algorithm lacks."""
        choice = cls.eval_network_choices[0] if choice is None else choice
        name = cls.name
        if choice not in EVAL_NETWORKS:
            raise ValueError(f"eval_networks={choice!r}: valid: {', '.join(EVAL_NETWORKS)}")
        if choice not in cls.eval_network_choices:
            raise ValueError(
                f"eval_networks={choice} is not available for {name}; valid for {name}: "
                f"{', '.join(cls.eval_network_choices)}"
            )
        return choice
