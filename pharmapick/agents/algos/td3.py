"""TD3 (Fujimoto et al. 2018) on TorchRL's ``TD3Loss``: twin critics, delayed actor and target updates, target
policy smoothing. The critic ensemble's parameters are stacked by TorchRL, so actor and critics have their own
encoders of the same architecture (a parameter shared with the actor cannot live in that stack)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite
from torchrl.objectives import TD3Loss

from pharmapick.agents.base import Agent, Losses, Metrics, register_algorithm, value_metrics
from pharmapick.agents.config import AlgoConfig
from pharmapick.agents.networks import make_actor, make_critic
from pharmapick.validation import setting


@dataclass
class TD3Config(AlgoConfig):
    """td3: the shared fields plus the delay, smoothing noise and ensemble size."""

    default_noise = "gaussian"

    name: str = "td3"
    policy_delay: int = setting(2, ge=1)
    """Actor and target updates happen every ``policy_delay`` critic updates."""
    target_policy_noise: float = setting(0.2, ge=0)
    """Std of the target-policy smoothing noise."""
    target_noise_clip: float = setting(0.5, ge=0)
    """Clip of the target-policy smoothing noise."""
    num_qvalue_nets: int = setting(2, ge=1)
    """Critics in the ensemble."""


@register_algorithm
class TD3(Agent):
    """Twin critics every update; the actor and the targets every ``policy_delay`` updates."""

    name = "td3"
    config_class = TD3Config

    def build(self, observation_spec: Composite, action_spec: Bounded) -> None:
        cfg = self.cfg
        self.actor = make_actor(cfg.network, observation_spec, action_spec)
        self.critic = make_critic(cfg.network, observation_spec, action_spec)
        self.loss = TD3Loss(
            self.actor,
            self.critic,
            action_spec=action_spec,
            num_qvalue_nets=cfg.num_qvalue_nets,
            policy_noise=cfg.target_policy_noise,
            noise_clip=cfg.target_noise_clip,
            loss_function=cfg.loss_function,
            deactivate_vmap=True,  # a loop over the 2 critics: vmap of these convs is ~5x slower on CPU
        )
        self.optimizers = self.actor_critic_optimizers(self.loss.actor_network_params, self.loss.qvalue_network_params)

    # forward_losses: none ahead of the steps (the actor loss must see the freshly stepped critics); the update's
    # noise step (Eq. 11-12) still comes before the critics and the actor step.

    def learn(self, batch: TensorDictBase, losses: Losses) -> Metrics:
        loss_value, meta = self.loss.value_loss(batch)
        self.step_optimizers(("critic",), loss_value)
        actor_updated = self.num_updates % self.cfg.policy_delay == 0
        if actor_updated:
            # Delayed policy and target updates, on the freshly stepped critics.
            loss_actor, _ = self.loss.actor_loss(batch)
            self.step_optimizers(("actor",), loss_actor)
            self.target_updater.step()
            self.extra["last_loss_actor"] = float(loss_actor.detach())
        return {
            "train/loss_actor": torch.tensor(self.extra.get("last_loss_actor", float("nan"))),
            "train/loss_value": loss_value.detach(),
            "train/actor_updated": torch.tensor(float(actor_updated)),
            **value_metrics(meta["pred_value"], meta["target_value"].expand_as(meta["pred_value"])),
        }

    def q_value(self, td: TensorDictBase) -> torch.Tensor:
        return ensemble_q_value(self, td)


def ensemble_q_value(agent: Agent, td: TensorDictBase) -> torch.Tensor:
    """Q(s, a) [*B] of the first critic of a TorchRL critic ensemble (its trained parameters live in the loss)."""
    loss = agent.loss
    sub = td.select(agent.cfg.network.observation_key, "action").to(agent.device)
    with loss.qvalue_network_params[0].to_module(loss.qvalue_network):
        out = loss.qvalue_network(sub)
    return out.get("state_action_value").squeeze(-1)
