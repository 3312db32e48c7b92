"""The algorithm interface: :class:`Agent`, the base class each algorithm of :mod:`pharmapick.agents.algos`
subclasses, and the registry it enters with :func:`register_algorithm`.

An algorithm is one class: its config dataclass (``config_class``, the Hydra ``algo`` group node, which also
holds the algorithm's facts: its default noise, the noises it accepts, the inference networks it offers),
:meth:`Agent.build` (networks, TorchRL loss, optimisers), optionally :meth:`Agent.forward_losses` (the loss terms on
the pre-step weights) and :meth:`Agent.learn` (the optimiser steps of one update). Everything else (noise and its
per-update step, target updater, value estimator, checkpoint state, candidate scoring) is common and lives here.

Metric names returned by :meth:`Agent.update` (values are detached 0-d tensors, so an update never waits on a
Python conversion; :func:`mean_metrics` averages a batch's updates into floats for the logger):

* every algo: ``train/loss_actor``, ``train/loss_value``, ``train/q_mean``, ``train/target_mean``,
  ``train/td_error``, ``train/actor_updated`` (1.0 if the actor stepped this call; td3 delays it, and then
  ``train/loss_actor`` repeats the last actor loss); each algorithm may add its own (sac: ``train/alpha``, ...).

:meth:`Agent.adapt_noise` is the exploration step of the same update (Eq. 11-12 for adaptive parameter noise):
``train/sigma`` and, for adaptive_param, ``train/param_noise_distance``. :meth:`Agent.update` calls it once, on the
same batch and before any optimiser step, so it is the whole learner step of the training loop
(:mod:`pharmapick.training.loop`): within one feature reuse it runs :meth:`Agent.forward_losses` and then the noise
step (so after a ddpg/self_ddpg loss the clean actor's pass of Eq. 11 costs only its head), then :meth:`Agent.learn`.
"""

from __future__ import annotations

import contextlib
import copy
from collections.abc import Iterable, Iterator, Mapping
from typing import Any, ClassVar

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import nn
from torchrl.data import Bounded, Composite
from torchrl.objectives import LossModule, ValueEstimators

from pharmapick.agents.config import ALGO_CONFIGS, AlgoConfig
from pharmapick.exploration.noise import make_noise, step_noise
from pharmapick.exploration.param_noise import AdaptiveParameterNoise, ParameterNoisePolicy
from pharmapick.objectives import FusedSoftUpdate

__all__ = ["ALGORITHMS", "Agent", "Losses", "Metrics", "mean_metrics", "register_algorithm"]

Metrics = dict[str, torch.Tensor]
Losses = Mapping[str, torch.Tensor]
"""What :meth:`Agent.forward_losses` hands :meth:`Agent.learn`: loss terms (with their graphs) by name."""

ALGORITHMS: dict[str, type[Agent]] = {}
"""Registered algorithms by name (filled by :func:`register_algorithm`)."""


_CONFIG_FACTS = ("default_noise", "noises", "eval_network_choices")


def register_algorithm(cls: type[Agent]) -> type[Agent]:
    """Class decorator: enter an :class:`Agent` subclass in :data:`ALGORITHMS` under ``cls.name``, and its config
    class in :data:`~pharmapick.agents.config.ALGO_CONFIGS`."""
    if cls.config_class().name != cls.name:
        raise TypeError(f"{cls.__name__}.config_class().name must be {cls.name!r}")
    misplaced = [fact for fact in _CONFIG_FACTS if hasattr(cls, fact)]  # the Agent base defines none of them
    if misplaced:
        facts = ", ".join(misplaced)
        raise TypeError(f"{cls.__name__} sets {facts}: an algorithm's facts live on its config class, not the Agent")
    ALGORITHMS[cls.name] = cls
    ALGO_CONFIGS[cls.name] = cls.config_class
    return cls


class Agent:
    """Everything one algorithm needs to act, learn and checkpoint (subclass it and :func:`register_algorithm`)."""

    name: ClassVar[str]
    """Registry name (also the ``algo.name`` config value)."""
    config_class: ClassVar[type[AlgoConfig]]
    """The algorithm's config dataclass; its ``name`` default is :attr:`name`, and its class attributes are the
    algorithm's facts (``default_noise``, ``noises``, ``eval_network_choices``)."""

    # Set by build():
    actor: TensorDictModule
    """Clean policy (deterministic for ddpg/td3/self_ddpg; use DETERMINISTIC exploration for sac evaluation)."""
    critic: TensorDictModule
    """Critic module as built (for td3/sac the trained ensemble's parameters live in ``loss``)."""
    loss: LossModule
    optimizers: dict[str, torch.optim.Optimizer]
    shared_encoder: bool = False
    """Whether actor and critic really share one encoder instance."""

    def __init__(self, cfg: AlgoConfig, observation_spec: Composite, action_spec: Bounded) -> None:
        if not isinstance(cfg, self.config_class):
            raise TypeError(f"{self.name} needs a {self.config_class.__name__}, got {type(cfg).__name__}")
        self.cfg = cfg
        # The resolved noise.kind (None -> the algorithm's default); it picks the noise's per-update step too.
        self.noise_kind = noise_kind = self.config_class.resolve_noise(cfg.noise.kind)
        # Networks the inference policy acts with: online or target (the resolved cfg.eval_networks).
        self.eval_networks = self.config_class.resolve_eval_networks(cfg.eval_networks)
        if isinstance(action_spec, Composite):
            action_spec = action_spec["action"]
        self.build(observation_spec, action_spec)
        self.make_value_estimator()
        self.target_updater = FusedSoftUpdate(self.loss, tau=cfg.tau)
        self.noise: nn.Module | None = make_noise(noise_kind, cfg.noise, self.actor, action_spec)
        # Exploration policy for collectors: the actor followed by the noise module (or the sac actor); parameter
        # noise acts with its perturbed actor alone (ParameterNoisePolicy).
        self.policy: TensorDictModuleBase
        if self.noise is None:
            self.policy = self.actor
        elif isinstance(self.noise, AdaptiveParameterNoise):
            self.policy = ParameterNoisePolicy(self.actor, self.noise)
        else:
            self.policy = TensorDictSequential(self.actor, self.noise)
        self.num_updates = 0
        self.extra: dict[str, Any] = {"noise": noise_kind}  # carried in checkpoints (e.g. td3's last actor loss)

    # -- what an algorithm defines -------------------------------------------------------------------------
    def build(self, observation_spec: Composite, action_spec: Bounded) -> None:
        """Set ``actor``, ``critic``, ``loss``, ``optimizers`` and ``shared_encoder``."""
        raise NotImplementedError

    def make_value_estimator(self) -> None:
        """Install the loss's TD target (default: TorchRL's TD(0) with ``gamma``)."""
        self.loss.make_value_estimator(ValueEstimators.TD0, gamma=self.cfg.gamma)

    def forward_losses(self, batch: TensorDictBase) -> Losses:
        """The loss terms :meth:`learn` steps on, computed on the pre-step weights inside :meth:`reused_encodings`
        (so no optimiser step here); default none (an algorithm whose later losses need stepped networks, td3)."""
        return {}

    def learn(self, batch: TensorDictBase, losses: Losses) -> Metrics:
        """One gradient step of every loss on a replay batch (and the target update), given what
        :meth:`forward_losses` computed on it; returns the metrics. The noise step is not its business."""
        raise NotImplementedError

    @property
    def device(self) -> torch.device:
        """Where the networks are (``trainer.device``; the planner's ``device=``)."""
        return next(self.loss.parameters()).device

    def q_value(self, td: TensorDictBase) -> torch.Tensor:
        """Q(s, a) [*B] of the trained (first) critic on td's observation and action (on the agent's device)."""
        sub = td.select(self.cfg.network.observation_key, "action").to(self.device)
        return self.critic(sub).get("state_action_value").squeeze(-1)

    @contextlib.contextmanager
    def target_networks(self) -> Iterator[None]:
        """Within the block, actor and critic hold their target (Polyak-averaged) weights (if offered)."""
        raise ValueError(f"{self.name} has no target networks for inference")
        yield  # pragma: no cover

    # -- common ----------------------------------------------------------------------------------------------
    def update(self, batch: TensorDictBase) -> Metrics:
        """One learner step on a replay batch: the loss terms, the noise step (Eq. 11-12) on the same batch and
        pre-step weights, the learning step (:meth:`learn`, Eq. 7-9) and the update counter."""
        with self.reused_encodings():
            losses = self.forward_losses(batch)
            noise = self.adapt_noise(batch)
        metrics = self.learn(batch, losses)
        self.num_updates += 1
        return {**noise, **metrics}

    def adapt_noise(self, batch: TensorDictBase) -> Metrics:
        """The exploration step of an update: adaptive_param adapts sigma to the action-space distance between
        the clean and the perturbed actor on ``batch`` (Eq. 11-12); every noise reports its scale."""
        return step_noise(self.noise_kind, self.noise, self.cfg.noise, batch)

    @contextlib.contextmanager
    def reused_encodings(self) -> Iterator[None]:
        """Within the block, the actor's and critic's crop encoders encode each (batch, parameters) pair once
        (:meth:`~pharmapick.agents.networks.CropEncoder.reuse_features`); do not step an optimiser inside it."""
        mods = [getattr(self.actor.module, "encoder", None), getattr(self.critic.module, "encoder", None)]
        with contextlib.ExitStack() as stack:
            for encoder in {id(m): m for m in mods if m is not None}.values():
                stack.enter_context(encoder.reuse_features())
            yield

    def step_optimizers(self, names: tuple[str, ...], loss: torch.Tensor) -> None:
        """Zero, backprop ``loss`` and step the named optimisers (with optional grad clipping)."""
        opts = [self.optimizers[n] for n in names]
        for opt in opts:
            opt.zero_grad(set_to_none=True)
        loss.backward()
        clip = self.cfg.optim.grad_clip
        for opt in opts:
            if clip is not None:
                torch.nn.utils.clip_grad_norm_([p for g in opt.param_groups for p in g["params"]], clip)
            opt.step()

    def adam(self, params: list[nn.Parameter], lr: float) -> torch.optim.Adam:
        """An Adam optimiser with the configured betas, eps and weight decay."""
        o = self.cfg.optim
        # fused=True: one kernel for all parameters (~4x faster than the per-parameter loop for these small nets).
        return torch.optim.Adam(params, lr=lr, betas=tuple(o.betas), eps=o.eps, weight_decay=o.weight_decay, fused=True)

    def actor_critic_optimizers(self, actor_params: Any, critic_params: Any) -> dict[str, torch.optim.Optimizer]:
        """``actor`` and ``critic`` optimisers; a parameter both hold (a shared encoder) goes to the critic's."""
        critic = [p for p in critic_params.values(True, True) if isinstance(p, nn.Parameter) and p.requires_grad]
        critic_ids = {id(p) for p in critic}
        actor = [
            p
            for p in actor_params.values(True, True)
            if isinstance(p, nn.Parameter) and p.requires_grad and id(p) not in critic_ids
        ]
        return {
            "actor": self.adam(actor, self.cfg.optim.lr_actor),
            "critic": self.adam(critic, self.cfg.optim.lr_critic),
        }

    def state_dict(self) -> dict[str, Any]:
        """Networks, targets, optimisers, noise state and counters, plus the algo name for checking."""
        return {
            "algo": self.name,
            "loss": self.loss.state_dict(),
            "noise": self.noise.state_dict() if self.noise is not None else None,
            "optimizers": {k: opt.state_dict() for k, opt in self.optimizers.items()},
            "num_updates": self.num_updates,
            "extra": dict(self.extra),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` saved (raises if it came from another algorithm). A state without
        ``optimizers`` (a policy pack for inference, :mod:`pharmapick.deploy.pack`) leaves the optimisers fresh."""
        if state["algo"] != self.name:
            raise ValueError(f"checkpoint is for algo '{state['algo']}', this agent is '{self.name}'")
        self.loss.load_state_dict(state["loss"])
        if self.noise is not None:
            self.noise.load_state_dict(state["noise"])
        for key, opt in self.optimizers.items() if "optimizers" in state else ():
            # torch.optim keeps the loaded moment tensors as-is: copy so an in-memory state is not aliased.
            opt.load_state_dict(copy.deepcopy(state["optimizers"][key]))
        self.num_updates = int(state["num_updates"])
        self.extra = dict(state["extra"])


def value_metrics(pred: torch.Tensor, target: torch.Tensor) -> Metrics:
    """``train/q_mean``, ``train/target_mean`` and ``train/td_error`` of a critic's prediction and target."""
    pred, target = pred.detach(), target.detach()
    return {
        "train/q_mean": pred.mean(),
        "train/target_mean": target.mean(),
        "train/td_error": (pred - target).pow(2).mean(),
    }


def mean_metrics(updates: Iterable[Metrics]) -> dict[str, float]:
    """Average each metric over a batch's updates into a float (NaN where every update had NaN)."""
    updates = list(updates)
    keys = dict.fromkeys(k for m in updates for k in m)
    return {k: float(torch.stack([m[k].float() for m in updates if k in m]).nanmean()) for k in keys}
