"""DDPG (Lillicrap et al. 2016) on TorchRL's ``DDPGLoss``, with the paper's networks and one shared encoder.

Equations (the paper's text lost them; these are the standard DDPG forms it cites):

* Eq. 7-8, critic target:  y = r + gamma * (1 - terminated) * Q'(s', mu'(s')), critic loss (Q(s, a) - y)^2.
  Episodes are one step (T = 1), so terminated is always True and y = r: :func:`~pharmapick.objectives.
  use_terminal_td0` skips the target passes then, and handles T > 1 unchanged.
* Actor:  maximise Q(s, mu(s)), i.e. loss_actor = -Q(s, mu(s)) with the critic held fixed.
* Eq. 9, soft target update:  theta' <- tau * theta + (1 - tau) * theta'.

``DDPGLoss(separate_losses=False)``: the shared encoder's parameters appear in both the actor's and the critic's
parameters. The value loss reaches the encoder through the critic; the actor loss runs the critic with detached
parameters but the actor with live ones, so dQ/da * da/dphi reaches the encoder too: in plain DDPG both losses
train a shared encoder (self_ddpg changes exactly that).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite
from torchrl.objectives import DDPGLoss

from pharmapick.agents.base import Agent, Losses, Metrics, register_algorithm, value_metrics
from pharmapick.agents.config import AlgoConfig
from pharmapick.agents.networks import make_actor, make_critic, make_encoder
from pharmapick.objectives import use_terminal_td0


@dataclass
class DDPGConfig(AlgoConfig):
    """ddpg: the shared AlgoConfig fields only."""

    default_noise = "gaussian"
    eval_network_choices = ("target", "online")

    name: str = "ddpg"


@register_algorithm
class DDPG(Agent):
    """Deterministic actor, one critic, both losses in one backward, target networks for inference."""

    name = "ddpg"
    config_class = DDPGConfig

    def detach_actor_features(self) -> bool:
        """Whether the actor sees its (shared) encoder's features as constants (self_ddpg's rule)."""
        return False

    def build(self, observation_spec: Composite, action_spec: Bounded) -> None:
        net = self.cfg.network
        encoder = make_encoder(net, observation_spec) if net.shared_encoder else None
        detach = encoder is not None and self.detach_actor_features()
        self.actor = make_actor(net, observation_spec, action_spec, encoder, detach_features=detach)
        self.critic = make_critic(net, observation_spec, action_spec, encoder)
        self.loss = DDPGLoss(
            self.actor,
            self.critic,
            loss_function=self.cfg.loss_function,
            delay_actor=True,
            delay_value=True,
            separate_losses=False,
        )
        self.optimizers = self.actor_critic_optimizers(self.loss.actor_network_params, self.loss.value_network_params)
        self.shared_encoder = net.shared_encoder

    def make_value_estimator(self) -> None:
        use_terminal_td0(self.loss, self.cfg.gamma)  # y = r without target-network passes when all terminal

    def forward_losses(self, batch: TensorDictBase) -> Losses:
        # DDPGLoss encodes the batch three times with the same parameters (value loss; actor loss's actor and its
        # detached critic): inside the update's reused_encodings the encoder does it once and hands out (detached)
        # copies, and the noise step's clean actor (Eq. 11, after this) reuses that encoding too.
        return dict(self.loss(batch).items())

    def learn(self, batch: TensorDictBase, losses: Losses) -> Metrics:
        # One backward over both losses: the actor loss sees detached critic parameters, so each head only gets
        # its own loss's gradient; a shared encoder gets what the actor module lets through.
        self.step_optimizers(("critic", "actor"), losses["loss_actor"] + losses["loss_value"])
        self.target_updater.step()
        return {
            "train/loss_actor": losses["loss_actor"].detach(),
            "train/loss_value": losses["loss_value"].detach(),
            "train/actor_updated": torch.ones(()),
            **value_metrics(losses["pred_value"], losses["target_value"]),
        }

    @contextlib.contextmanager
    def target_networks(self) -> Iterator[None]:
        # Nested ``with`` (not an ExitStack: a TensorDict's __exit__ result cannot be tested for truth).
        with self.loss.target_actor_network_params.to_module(self.actor):
            with self.loss.target_value_network_params.to_module(self.critic):
                yield
