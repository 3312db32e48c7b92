"""Settings every algorithm shares: :class:`AlgoConfig` (the base of each algorithm's own config, which is the
Hydra ``algo`` group node) and :class:`OptimConfig`. Algorithm-specific fields live in the algorithm's module
(:mod:`pharmapick.agents.algos`)."""

from __future__ import annotations

from dataclasses import dataclass, field

from omegaconf import MISSING

from pharmapick.agents.networks import NetworkConfig
from pharmapick.exploration.noise import NoiseConfig

__all__ = ["AlgoConfig", "OptimConfig"]


@dataclass
class OptimConfig:
    """Adam settings; the paper's defaults."""

    lr_actor: float = 1e-3
    """Actor learning rate (paper: 0.001)."""
    lr_critic: float = 1e-3
    """Critic learning rate; a shared encoder is stepped by the critic optimiser."""
    betas: tuple[float, float] = (0.9, 0.999)
    """Adam decay rates (paper: 0.9, 0.999)."""
    eps: float = 1e-8
    """Adam numerical-stability term (paper: 1e-8)."""
    weight_decay: float = 0.0
    """L2 weight decay for every optimiser."""
    grad_clip: float | None = None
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
    gamma: float = 0.99
    """Discount; irrelevant for one-step episodes (terminated=True) but used when T > 1."""
    tau: float = 0.005
    """Soft target-update rate, Eq. 9: theta' <- tau * theta + (1 - tau) * theta'."""
    loss_function: str = "l2"
    """TD loss: l1 | l2 | smooth_l1."""
    eval_networks: str | None = None
    """Inference networks: ``online`` (the trained actor and critic) or ``target`` (their Polyak averages, Eq. 9,
    which with one-step episodes never enter the loss and act as a weight EMA); None: the algorithm's default
    (ddpg, self_ddpg: target; td3, sac: online, SAC has no target actor)."""
    refine_samples: int = 0
    """Inference only: score mu(s) and this many actions around it, N(mu(s), refine_sigma^2) clipped to [-1, 1],
    with the critic and act on the best (QT-Opt's CEM, one round); 0 acts on mu(s)."""
    refine_sigma: float = 0.1
    """Inference only: std of the refinement samples (action units)."""
