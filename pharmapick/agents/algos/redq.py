"""REDQ (Chen et al. 2021, "Randomized Ensembled Double Q-Learning") on TorchRL's ``REDQLoss``: SAC's TanhNormal
actor and learned entropy temperature with an ensemble of critics, each update's target taken as the minimum over a
random subset of them and the actor trained on the ensemble's mean. Added as the benchmark's fifth entry, to show
that an algorithm enters the leaderboard as one module and one ``conf/algo`` file. The original's high
update-to-data ratio (20) is not copied: every algorithm here runs ``trainer.updates_per_batch`` per batch, so the
comparison is at the same learner budget. Like SAC it explores through its own stochastic policy (no noise)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite
from torchrl.objectives import REDQLoss

from pharmapick.agents.algos.td3 import ensemble_q_value
from pharmapick.agents.base import Agent, Losses, Metrics, register_algorithm
from pharmapick.agents.config import AlgoConfig
from pharmapick.agents.networks import make_critic, make_sac_actor
from pharmapick.validation import Violation, setting


@dataclass
class REDQConfig(AlgoConfig):
    """redq: the shared fields plus the ensemble, its subset and the entropy temperature."""

    default_noise = "none"
    noises = ("none",)

    name: str = "redq"
    num_qvalue_nets: int = setting(10, ge=2)
    """Critics in the ensemble (the paper's N = 10)."""
    sub_sample_len: int = setting(2, ge=1)
    """Critics drawn at random for each update's target minimum (the paper's M = 2); at most num_qvalue_nets."""
    alpha_init: float = setting(1.0, gt=0)
    """Initial entropy temperature."""
    fixed_alpha: bool = False
    """Keep the temperature fixed at alpha_init."""
    lr_alpha: float = setting(3e-4, gt=0)
    """Temperature learning rate."""
    min_alpha: float = setting(0.1, gt=0)
    """Lower clamp of the temperature (REDQLoss always clamps; SAC's loss here does not)."""
    max_alpha: float = setting(10.0, gt=0)
    """Upper clamp of the temperature."""

    def constraints(self) -> Iterator[Violation]:
        yield from super().constraints()
        if self.sub_sample_len > self.num_qvalue_nets:
            yield Violation(
                "sub_sample_len", self.sub_sample_len, f"must be <= num_qvalue_nets ({self.num_qvalue_nets})"
            )


@register_algorithm
class REDQ(Agent):
    """One backward over the critic, actor and temperature losses per update (the actor's critic passes use
    detached copies of the critics' parameters, so the sum steps each network by its own loss)."""

    name = "redq"
    config_class = REDQConfig

    def build(self, observation_spec: Composite, action_spec: Bounded) -> None:
        cfg = self.cfg
        self.actor = make_sac_actor(cfg.network, observation_spec, action_spec)
        self.critic = make_critic(cfg.network, observation_spec, action_spec)
        self.loss = REDQLoss(
            self.actor,
            self.critic,
            num_qvalue_nets=cfg.num_qvalue_nets,
            sub_sample_len=cfg.sub_sample_len,
            loss_function=cfg.loss_function,
            alpha_init=cfg.alpha_init,
            min_alpha=cfg.min_alpha,
            max_alpha=cfg.max_alpha,
            fixed_alpha=cfg.fixed_alpha,
            action_spec=action_spec,
            deactivate_vmap=True,  # a loop over the critics: the encoders' feature reuse needs real tensors
        )
        _ = self.loss.target_entropy  # REDQLoss registers this buffer on first use: a fresh agent loads checkpoints
        self.optimizers = self.actor_critic_optimizers(self.loss.actor_network_params, self.loss.qvalue_network_params)
        if not cfg.fixed_alpha:
            self.optimizers["alpha"] = self.adam([self.loss.log_alpha], cfg.lr_alpha)

    def forward_losses(self, batch: TensorDictBase) -> Losses:
        losses = dict(self.loss(batch).items())
        with torch.no_grad():
            losses["q_value"] = self.q_value(batch)  # the first critic before the step
        return losses

    def learn(self, batch: TensorDictBase, losses: Losses) -> Metrics:
        names = ("critic", "actor", "alpha") if "alpha" in self.optimizers else ("critic", "actor")
        self.step_optimizers(names, losses["loss_qvalue"] + losses["loss_actor"] + losses["loss_alpha"])
        self.target_updater.step()
        return {
            "train/loss_actor": losses["loss_actor"].detach(),
            "train/loss_value": losses["loss_qvalue"].detach(),
            "train/loss_alpha": losses["loss_alpha"].detach(),
            "train/alpha": losses["alpha"].detach(),
            "train/entropy": losses["entropy"].detach(),
            "train/actor_updated": torch.ones(()),
            "train/q_mean": losses["q_value"].mean(),
            "train/target_mean": losses["target_value"].detach().float().mean(),
            "train/td_error": batch.get("td_error").float().mean(),  # REDQLoss writes the squared error already
        }

    def q_value(self, td: TensorDictBase) -> torch.Tensor:
        return ensemble_q_value(self, td)
