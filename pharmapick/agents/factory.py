"""Agent registry: ``make_agent(algo, cfg, observation_spec, action_spec)`` for ddpg, td3, sac and self_ddpg.

Every algorithm uses the networks of :mod:`pharmapick.agents.networks`, so comparisons are fair. Encoder
sharing:

* ddpg, self_ddpg: one encoder instance in actor and critic (``network.shared_encoder``, default True). ddpg
  uses TorchRL's ``DDPGLoss(separate_losses=False)`` (both losses reach the encoder); self_ddpg uses
  :class:`~pharmapick.objectives.self_ddpg.SelfDDPGLoss` (TD loss only, see its docstring).
* td3, sac: TorchRL stacks the critic ensemble's parameters for ``vmap``; a parameter shared with the actor
  cannot live in that stack (``separate_losses=False`` re-samples fresh copies, ``True`` freezes them for the
  TD loss). So these two always build separate actor and critic encoders of the same architecture.

The shared encoder is stepped by the critic optimiser only (one Adam state per parameter).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import torch
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import nn
from torchrl.data import Bounded, Composite
from torchrl.modules import AdditiveGaussianModule, OrnsteinUhlenbeckProcessModule
from torchrl.objectives import DDPGLoss, LossModule, SACLoss, TD3Loss, ValueEstimators

from pharmapick.agents.config import AgentConfig
from pharmapick.agents.networks import make_actor, make_critic, make_encoder, make_sac_actor
from pharmapick.exploration.param_noise import AdaptiveParameterNoise
from pharmapick.objectives import FusedSoftUpdate, SelfDDPGLoss, use_terminal_td0

__all__ = ["ALGOS", "NOISES", "Agent", "make_agent", "make_noise", "check_algo_noise", "check_eval_networks"]

NOISES: tuple[str, ...] = ("none", "gaussian", "ou", "adaptive_param")
_DEFAULT_NOISE = {"ddpg": "gaussian", "td3": "gaussian", "sac": "none", "self_ddpg": "adaptive_param"}
# SAC explores through its own stochastic policy; adding action or parameter noise on top of a sampled
# TanhNormal action breaks the entropy bookkeeping its loss relies on.
# Inference networks: the DDPG family acts with its Polyak-averaged target networks (see AgentConfig.eval_networks).
_DEFAULT_EVAL_NETWORKS = {"ddpg": "target", "self_ddpg": "target", "td3": "online", "sac": "online"}
_ALLOWED_NOISE = {"ddpg": set(NOISES), "td3": set(NOISES), "self_ddpg": set(NOISES), "sac": {"none"}}


@dataclass
class Agent:
    """Everything one algorithm needs to act, learn and checkpoint."""

    algo: str
    cfg: AgentConfig
    actor: TensorDictModule
    """Clean policy (deterministic for ddpg/td3/self_ddpg; use DETERMINISTIC exploration for sac
    evaluation)."""
    critic: TensorDictModule
    """Critic module as built (for td3/sac the trained ensemble's parameters live in ``loss``)."""
    policy: TensorDictModuleBase
    """Exploration policy for collectors: the actor followed by the noise module (or the sac actor)."""
    noise: nn.Module | None
    loss: LossModule
    target_updater: FusedSoftUpdate
    optimizers: dict[str, torch.optim.Optimizer]
    shared_encoder: bool
    """Whether actor and critic really share one encoder instance."""
    eval_networks: str = "online"
    """Networks the inference policy acts with: online or target (resolved ``AgentConfig.eval_networks``)."""
    num_updates: int = 0
    extra: dict[str, Any] = field(default_factory=dict)
    """Book-keeping carried in checkpoints (e.g. td3's last actor loss)."""

    def state_dict(self) -> dict[str, Any]:
        """Networks, targets, optimisers, noise state and counters, plus the algo name for checking."""
        return {
            "algo": self.algo,
            "loss": self.loss.state_dict(),
            "noise": self.noise.state_dict() if self.noise is not None else None,
            "optimizers": {k: opt.state_dict() for k, opt in self.optimizers.items()},
            "num_updates": self.num_updates,
            "extra": dict(self.extra),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` saved (raises if it came from another algorithm)."""
        if state["algo"] != self.algo:
            raise ValueError(f"checkpoint is for algo '{state['algo']}', this agent is '{self.algo}'")
        self.loss.load_state_dict(state["loss"])
        if self.noise is not None:
            self.noise.load_state_dict(state["noise"])
        for key, opt in self.optimizers.items():
            # torch.optim keeps the loaded moment tensors as-is: copy so an in-memory state is not aliased.
            opt.load_state_dict(copy.deepcopy(state["optimizers"][key]))
        self.num_updates = int(state["num_updates"])
        self.extra = dict(state["extra"])


def check_algo_noise(algo: str, noise: str | None) -> str:
    """Resolve the noise kind for ``algo`` (None -> default) and reject unknown or impossible pairs."""
    if algo not in _ALLOWED_NOISE:
        raise ValueError(f"unknown algo '{algo}'; valid algos: {sorted(_ALLOWED_NOISE)}")
    noise = _DEFAULT_NOISE[algo] if noise is None else noise
    if noise not in NOISES:
        raise ValueError(f"unknown noise '{noise}'; valid noises: {list(NOISES)}")
    if noise not in _ALLOWED_NOISE[algo]:
        raise ValueError(
            f"noise '{noise}' is not valid with algo '{algo}': {algo} explores through its stochastic "
            "policy; "
            f"valid noises for {algo}: {sorted(_ALLOWED_NOISE[algo])}"
        )
    return noise


def check_eval_networks(algo: str, choice: str | None) -> str:
    """Resolve ``eval_networks`` for ``algo`` (None -> its default); ``target`` is for the DDPG family only."""
    choice = _DEFAULT_EVAL_NETWORKS[algo] if choice is None else choice
    if choice not in ("online", "target"):
        raise ValueError(f"eval_networks={choice!r}: valid: online, target")
    if choice == "target" and _DEFAULT_EVAL_NETWORKS[algo] != "target":
        raise ValueError(f"eval_networks=target is not available for {algo}; valid for {algo}: online")
    return choice


def make_noise(kind: str, cfg: AgentConfig, actor: TensorDictModule, action_spec: Bounded) -> nn.Module | None:
    """Noise registry: ``none|gaussian|ou|adaptive_param`` -> a module placed after the actor."""
    n = cfg.noise
    if kind == "none":
        return None
    if kind == "gaussian":
        return AdditiveGaussianModule(
            spec=action_spec, sigma_init=n.sigma, sigma_end=n.sigma_end, annealing_num_steps=n.annealing_steps
        )
    if kind == "ou":
        return OrnsteinUhlenbeckProcessModule(
            spec=action_spec, theta=n.ou_theta, sigma=n.sigma, annealing_num_steps=n.annealing_steps
        )
    if kind == "adaptive_param":
        return AdaptiveParameterNoise(
            actor,
            sigma_init=n.param_sigma_init,
            target_std=n.param_target_std,
            alpha=n.param_alpha,
            sigma_min=n.param_sigma_min,
            sigma_max=n.param_sigma_max,
            resample_every=n.param_resample_every,
            adapt_every=n.param_adapt_every,
            seed=n.seed,
        )
    raise ValueError(f"unknown noise '{kind}'; valid noises: {list(NOISES)}")


def _adam(params: list[nn.Parameter], lr: float, cfg: AgentConfig) -> torch.optim.Adam:
    o = cfg.optim
    # fused=True: one kernel for all parameters (~4x faster than the per-parameter loop for these small nets).
    return torch.optim.Adam(params, lr=lr, betas=tuple(o.betas), eps=o.eps, weight_decay=o.weight_decay, fused=True)


def _split_params(actor_params: Any, critic_params: Any) -> tuple[list[nn.Parameter], list[nn.Parameter]]:
    """Actor-only and critic (incl. shared) parameter lists, each parameter in exactly one list."""
    critic = [p for p in critic_params.values(True, True) if isinstance(p, nn.Parameter) and p.requires_grad]
    critic_ids = {id(p) for p in critic}
    actor = [
        p
        for p in actor_params.values(True, True)
        if isinstance(p, nn.Parameter) and p.requires_grad and id(p) not in critic_ids
    ]
    return actor, critic


def _build_ddpg_like(algo: str, cfg: AgentConfig, obs_spec: Composite, act_spec: Bounded) -> dict[str, Any]:
    net = cfg.network
    encoder = make_encoder(net, obs_spec) if net.shared_encoder else None
    actor = make_actor(net, obs_spec, act_spec, encoder)
    critic = make_critic(net, obs_spec, act_spec, encoder)
    kw = {"loss_function": cfg.loss_function, "delay_actor": True, "delay_value": True}
    if algo == "self_ddpg":
        loss = SelfDDPGLoss(actor, critic, actor_encoder_grad=cfg.actor_encoder_grad, **kw)
    else:
        loss = DDPGLoss(actor, critic, separate_losses=False, **kw)
    actor_p, critic_p = _split_params(loss.actor_network_params, loss.value_network_params)
    optims = {
        "actor": _adam(actor_p, cfg.optim.lr_actor, cfg),
        "critic": _adam(critic_p, cfg.optim.lr_critic, cfg),
    }
    return {
        "actor": actor,
        "critic": critic,
        "loss": loss,
        "optimizers": optims,
        "shared": net.shared_encoder,
    }


def _build_td3(algo: str, cfg: AgentConfig, obs_spec: Composite, act_spec: Bounded) -> dict[str, Any]:
    actor = make_actor(cfg.network, obs_spec, act_spec)
    critic = make_critic(cfg.network, obs_spec, act_spec)
    loss = TD3Loss(
        actor,
        critic,
        action_spec=act_spec,
        num_qvalue_nets=cfg.num_qvalue_nets,
        policy_noise=cfg.target_policy_noise,
        noise_clip=cfg.target_noise_clip,
        loss_function=cfg.loss_function,
        deactivate_vmap=True,  # a loop over the 2 critics: vmap of these convs is ~5x slower on CPU
    )
    actor_p, critic_p = _split_params(loss.actor_network_params, loss.qvalue_network_params)
    optims = {
        "actor": _adam(actor_p, cfg.optim.lr_actor, cfg),
        "critic": _adam(critic_p, cfg.optim.lr_critic, cfg),
    }
    return {"actor": actor, "critic": critic, "loss": loss, "optimizers": optims, "shared": False}


def _build_sac(algo: str, cfg: AgentConfig, obs_spec: Composite, act_spec: Bounded) -> dict[str, Any]:
    actor = make_sac_actor(cfg.network, obs_spec, act_spec)
    critic = make_critic(cfg.network, obs_spec, act_spec)
    loss = SACLoss(
        actor,
        critic,
        num_qvalue_nets=cfg.num_qvalue_nets,
        loss_function=cfg.loss_function,
        alpha_init=cfg.alpha_init,
        fixed_alpha=cfg.fixed_alpha,
        action_spec=act_spec,
        deactivate_vmap=True,  # a loop over the 2 critics: vmap of these convs is ~5x slower on CPU
    )
    actor_p, critic_p = _split_params(loss.actor_network_params, loss.qvalue_network_params)
    optims = {
        "actor": _adam(actor_p, cfg.optim.lr_actor, cfg),
        "critic": _adam(critic_p, cfg.optim.lr_critic, cfg),
    }
    if not cfg.fixed_alpha:
        optims["alpha"] = _adam([loss.log_alpha], cfg.optim.lr_alpha, cfg)
    return {"actor": actor, "critic": critic, "loss": loss, "optimizers": optims, "shared": False}


_BUILDERS: dict[str, Callable[..., dict[str, Any]]] = {
    "ddpg": _build_ddpg_like,
    "self_ddpg": _build_ddpg_like,
    "td3": _build_td3,
    "sac": _build_sac,
}
ALGOS: tuple[str, ...] = tuple(_BUILDERS)


def make_agent(algo_name: str, cfg: AgentConfig | None, observation_spec: Composite, action_spec: Bounded) -> Agent:
    """Build an :class:`Agent` for ``algo_name`` (one of :data:`ALGOS`) from the env's specs."""
    if algo_name not in _BUILDERS:
        raise ValueError(f"unknown algo '{algo_name}'; valid algos: {sorted(_BUILDERS)}")
    cfg = cfg if cfg is not None else AgentConfig()
    noise_kind = check_algo_noise(algo_name, cfg.noise.kind)
    eval_networks = check_eval_networks(algo_name, cfg.eval_networks)
    if isinstance(action_spec, Composite):
        action_spec = action_spec["action"]
    parts = _BUILDERS[algo_name](algo_name, cfg, observation_spec, action_spec)
    loss: LossModule = parts["loss"]
    loss.make_value_estimator(ValueEstimators.TD0, gamma=cfg.gamma)
    if isinstance(loss, DDPGLoss):
        use_terminal_td0(loss, cfg.gamma)  # y = r without target-network passes when the batch is all terminal
    target_updater = FusedSoftUpdate(loss, tau=cfg.tau)
    actor = parts["actor"]
    noise = make_noise(noise_kind, cfg, actor, action_spec)
    policy = actor if noise is None else TensorDictSequential(actor, noise)
    return Agent(
        algo=algo_name,
        cfg=cfg,
        actor=actor,
        critic=parts["critic"],
        policy=policy,
        noise=noise,
        loss=loss,
        target_updater=target_updater,
        optimizers=parts["optimizers"],
        shared_encoder=parts["shared"],
        eval_networks=eval_networks,
        extra={"noise": noise_kind},
    )
