"""Settings every algorithm shares: :class:`AlgoConfig` (the base of each algorithm's own config, which is the
Hydra ``algo`` group node) and :class:`OptimConfig`. Algorithm-specific fields live in the algorithm's module
(:mod:`pharmapick.agents.algos`)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

from omegaconf import MISSING

from pharmapick.agents.networks import NetworkConfig
from pharmapick.exploration.noise import NoiseConfig
from pharmapick.validation import Violation, setting

__all__ = ["EVAL_NETWORKS", "LOSS_FUNCTIONS", "AlgoConfig", "OptimConfig"]

LOSS_FUNCTIONS: tuple[str, ...] = ("l1", "l2", "smooth_l1")
"""The TD distances TorchRL's losses take (``torchrl.objectives.utils.distance_loss``)."""
EVAL_NETWORKS: tuple[str, ...] = ("online", "target")
"""Networks an agent can act with at inference; each algorithm offers some (``Agent.eval_network_choices``)."""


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
        inference networks (its own resolvers say why not)."""
        from pharmapick.agents.base import ALGORITHMS

        cls = ALGORITHMS.get(self.name)
        if cls is None:
            yield Violation("name", self.name, f"must be one of {', '.join(sorted(ALGORITHMS))}")
            return
        if not isinstance(self, cls.config_class):
            mine = type(self).__name__
            yield Violation("name", self.name, f"not the algorithm of a {mine}; choose it with algo={self.name}")
            return
        for key, value, resolve in (
            ("noise.kind", self.noise.kind, cls.resolve_noise),
            ("eval_networks", self.eval_networks, cls.resolve_eval_networks),
        ):
            try:
                resolve(value)
            except ValueError as err:
                yield Violation(key, value, str(err))
