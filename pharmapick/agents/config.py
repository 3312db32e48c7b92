"""Typed, documented configuration for agents (Hydra groups ``algo=`` and ``noise=`` map onto these)."""

from __future__ import annotations

from dataclasses import dataclass, field

from pharmapick.agents.networks import NetworkConfig

__all__ = ["OptimConfig", "NoiseConfig", "AgentConfig"]


@dataclass
class OptimConfig:
    """Adam settings; the paper's defaults."""

    lr_actor: float = 1e-3
    """Actor learning rate (paper: 0.001)."""
    lr_critic: float = 1e-3
    """Critic learning rate; a shared encoder is stepped by the critic optimiser."""
    lr_alpha: float = 3e-4
    """SAC temperature learning rate (sac only)."""
    betas: tuple[float, float] = (0.9, 0.999)
    """Adam decay rates (paper: 0.9, 0.999)."""
    eps: float = 1e-8
    """Adam numerical-stability term (paper: 1e-8)."""
    weight_decay: float = 0.0
    """L2 weight decay for every optimiser."""
    grad_clip: float | None = None
    """Max global grad norm per optimiser step; None disables clipping."""


@dataclass
class NoiseConfig:
    """Exploration noise; ``kind`` selects one of ``none|gaussian|ou|adaptive_param``."""

    kind: str | None = None
    """Noise kind; None picks the algorithm's default (ddpg/td3: gaussian, self_ddpg: adaptive_param, sac:
    none)."""
    sigma: float = 0.2
    """gaussian: initial action-noise std; ou: OU sigma."""
    sigma_end: float = 0.2
    """gaussian: final std after annealing (equal to sigma = constant)."""
    annealing_steps: int = 10_000
    """gaussian/ou: steps over which the noise scale anneals."""
    ou_theta: float = 0.15
    """ou: mean-reversion rate. With one-step episodes OU restarts every step (is_init), acting like white
    noise."""
    param_sigma_init: float = 0.1
    """adaptive_param: initial parameter std (Plappert et al.: 0.1)."""
    param_target_std: float = 0.2
    """adaptive_param: delta, the desired action-space distance (paper/issue: 0.2)."""
    param_alpha: float = 1.01
    """adaptive_param: adaptation factor (paper/issue: 1.01)."""
    param_sigma_min: float = 1e-3
    """adaptive_param: lower clip of sigma."""
    param_sigma_max: float = 1.0
    """adaptive_param: upper clip of sigma."""
    param_resample_every: int | None = None
    """adaptive_param: also resample every N policy calls (None: only at episode starts via is_init)."""
    param_adapt_every: int = 1
    """adaptive_param: adapt sigma every K gradient updates."""
    seed: int | None = None
    """adaptive_param: perturbation generator seed (None: drawn from torch's global RNG)."""


@dataclass
class AgentConfig:
    """Everything ``make_agent`` needs besides the specs."""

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
    policy_delay: int = 2
    """td3: actor and target updates happen every ``policy_delay`` critic updates."""
    target_policy_noise: float = 0.2
    """td3: std of the target-policy smoothing noise."""
    target_noise_clip: float = 0.5
    """td3: clip of the target-policy smoothing noise."""
    num_qvalue_nets: int = 2
    """td3/sac: number of critics in the ensemble."""
    alpha_init: float = 1.0
    """sac: initial entropy temperature."""
    fixed_alpha: bool = False
    """sac: keep the temperature fixed at alpha_init."""
    eval_networks: str | None = None
    """Inference networks: ``online`` (the trained actor and critic) or ``target`` (their Polyak averages, Eq. 9,
    which with one-step episodes never enter the loss and act as a weight EMA); None: the algorithm's default
    (ddpg, self_ddpg: target; td3, sac: online, SAC has no target actor)."""
    refine_samples: int = 0
    """Inference only: score mu(s) and this many actions around it, N(mu(s), refine_sigma^2) clipped to [-1, 1],
    with the critic and act on the best (QT-Opt's CEM, one round); 0 acts on mu(s)."""
    refine_sigma: float = 0.1
    """Inference only: std of the refinement samples (action units)."""
    actor_encoder_grad: bool = False
    """self_ddpg: let the actor loss reach the shared encoder too (default: TD loss only, see
    SelfDDPGLoss)."""
