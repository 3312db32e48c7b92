"""The paper's self-learning DDPG: DDPG with one encoder shared by actor and critic and trained by the critic's TD
loss only, and adaptive parameter-space noise (Eq. 10-12, :mod:`pharmapick.exploration.param_noise`).

Shared-encoder rule (``actor_encoder_grad=False``, the default):

* the shared encoder is trained by the critic's TD loss only;
* the actor head is trained by the actor loss only (it sees the encoder's features as constants);
* the critic head is trained by the TD loss only.

Why: the paper's Q network "adopts the same convolutional network as the policy network and shares the
parameters"; the features must support Q(s, a), and letting the deterministic policy gradient also push the
encoder makes the critic's inputs drift under it (the reason SAC-AE/DrQ block actor gradients into a shared
encoder). Implemented the SAC-AE/DrQ way, with public API only: the actor module detaches its encoder's features
(``GraspActor(detach_features=True)``) and the loss is TorchRL's plain ``DDPGLoss``; the value loss never runs the
actor on s (and the target pass on s' runs without gradients), so only the actor loss is affected.
``actor_encoder_grad=True`` is plain DDPG (both losses reach the encoder). With ``network.shared_encoder=False``
each network trains its own encoder, as in DDPG.
"""

from __future__ import annotations

from dataclasses import dataclass

from pharmapick.agents.algos.ddpg import DDPG, DDPGConfig
from pharmapick.agents.base import register_algorithm


@dataclass
class SelfDDPGConfig(DDPGConfig):
    """self_ddpg: DDPG's fields plus the shared-encoder rule."""

    default_noise = "adaptive_param"

    name: str = "self_ddpg"
    actor_encoder_grad: bool = False
    """Let the actor loss reach the shared encoder too (default: TD loss only, see this module)."""


@register_algorithm
class SelfDDPG(DDPG):
    """DDPG whose actor loss does not reach the encoder it shares with the critic."""

    name = "self_ddpg"
    config_class = SelfDDPGConfig

    def detach_actor_features(self) -> bool:
        return not self.cfg.actor_encoder_grad
