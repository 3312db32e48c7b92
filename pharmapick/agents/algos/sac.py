"""SAC (Haarnoja et al. 2018) on TorchRL's ``SACLoss``: a TanhNormal actor over the same encoder/head design, twin
critics and a learned entropy temperature. Explores through its own stochastic policy, so it takes no action or
parameter noise (noise on a sampled action breaks the entropy bookkeeping its loss relies on)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite
from torchrl.objectives import SACLoss

from pharmapick.agents.algos.td3 import ensemble_q_value
from pharmapick.agents.base import Agent, Losses, Metrics, register_algorithm
from pharmapick.agents.config import AlgoConfig
from pharmapick.agents.networks import make_critic, make_sac_actor
from pharmapick.validation import setting


@dataclass
class SACConfig(AlgoConfig):
    """sac: the shared fields plus the ensemble size and the entropy temperature."""

    default_noise = "none"
    noises = ("none",)

    name: str = "sac"
    num_qvalue_nets: int = setting(2, ge=1)
    """Critics in the ensemble."""
    alpha_init: float = setting(1.0, gt=0)
    """Initial entropy temperature."""
    fixed_alpha: bool = False
    """Keep the temperature fixed at alpha_init."""
    lr_alpha: float = setting(3e-4, gt=0)
    """Temperature learning rate."""


@register_algorithm
class SAC(Agent):
    """One backward over the critic, actor and temperature losses per update."""

    name = "sac"
    config_class = SACConfig

    def build(self, observation_spec: Composite, action_spec: Bounded) -> None:
        cfg = self.cfg
        self.actor = make_sac_actor(cfg.network, observation_spec, action_spec)
        self.critic = make_critic(cfg.network, observation_spec, action_spec)
        self.loss = SACLoss(
            self.actor,
            self.critic,
            num_qvalue_nets=cfg.num_qvalue_nets,
            loss_function=cfg.loss_function,
            alpha_init=cfg.alpha_init,
            fixed_alpha=cfg.fixed_alpha,
            action_spec=action_spec,
            deactivate_vmap=True,  # a loop over the 2 critics: vmap of these convs is ~5x slower on CPU
        )
        self.optimizers = self.actor_critic_optimizers(self.loss.actor_network_params, self.loss.qvalue_network_params)
        if not cfg.fixed_alpha:
            self.optimizers["alpha"] = self.adam([self.loss.log_alpha], cfg.lr_alpha)

    def forward_losses(self, batch: TensorDictBase) -> Losses:
        # The actor loss runs both critics on the batch again with detached copies of their parameters: inside the
        # update's reused_encodings those passes reuse the value loss's encodings (detached) instead of
        # recomputing them.
        losses = dict(self.loss(batch).items())
        with torch.no_grad():
            losses["q_value"] = self.q_value(batch)  # the first critic before the step, from the value loss's pass
        return losses

    def learn(self, batch: TensorDictBase, losses: Losses) -> Metrics:
        names = ("critic", "actor", "alpha") if "alpha" in self.optimizers else ("critic", "actor")
        # The actor loss reads detached critics and the alpha loss detached log-probs, so one backward is clean.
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
            "train/target_mean": torch.tensor(float("nan")),  # SACLoss does not expose its soft target
            "train/td_error": batch.get("td_error").float().pow(2).mean(),
        }

    def q_value(self, td: TensorDictBase) -> torch.Tensor:
        return ensemble_q_value(self, td)
