"""The self-learning DDPG loss: TorchRL's DDPGLoss with the paper's shared-encoder update rule.

Equations (the paper's text lost them; these are the standard DDPG forms it cites):

* Eq. 7-8, critic target:  y = r + gamma * (1 - terminated) * Q'(s', mu'(s')), critic loss (Q(s, a) - y)^2.
  Episodes are one step (T = 1), so terminated is always True and y = r; the TD0 estimator used by
  ``DDPGLoss`` handles T > 1 unchanged.
* Actor:  maximise Q(s, mu(s)), i.e. loss_actor = -Q(s, mu(s)) with the critic held fixed.
* Eq. 9, soft target update:  theta' <- tau * theta + (1 - tau) * theta' (``torchrl.objectives.SoftUpdate``).

Shared-encoder rule. In ``DDPGLoss(separate_losses=False)`` the shared encoder's parameters appear in both
``actor_network_params`` and ``value_network_params`` (the same ``nn.Parameter`` objects). ``loss_value`` runs
the critic with live parameters, so the TD loss reaches the encoder. ``loss_actor`` runs the actor with live
parameters and then the critic with *detached* parameters: the critic's own use of the encoder (its image
stream) is cut, but the actor's use of the encoder still carries dQ/da * da/dphi into the encoder. So in plain
DDPGLoss both losses train a shared encoder. ``separate_losses=True`` would instead train it on the actor loss
only, which is the opposite of the paper's Q-network-driven feature learning.

:class:`SelfDDPGLoss` (default ``actor_encoder_grad=False``) makes the rule:

* the shared encoder is trained by the critic's TD loss only;
* the actor head is trained by the actor loss only (it sees the encoder's features as constants);
* the critic head is trained by the TD loss only.

Why: the paper's Q network "adopts the same convolutional network as the policy network and shares the
parameters"; the features must support Q(s, a), and letting the deterministic policy gradient also push the
encoder makes the critic's inputs drift under it (the same reason SAC-AE/DrQ block actor gradients into a
shared encoder). ``actor_encoder_grad=True`` restores plain DDPGLoss behaviour (both losses reach it).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torchrl.objectives import DDPGLoss

__all__ = ["SelfDDPGLoss"]


class SelfDDPGLoss(DDPGLoss):
    """DDPGLoss whose actor loss does not back-propagate into parameters shared with the critic."""

    def __init__(
        self,
        actor_network: TensorDictModule,
        value_network: TensorDictModule,
        *,
        actor_encoder_grad: bool = False,
        **kwargs,
    ) -> None:
        if kwargs.pop("separate_losses", False):
            raise ValueError(
                "SelfDDPGLoss needs separate_losses=False: the TD loss must reach the shared encoder; "
                "use actor_encoder_grad to choose whether the actor loss reaches it too"
            )
        super().__init__(actor_network, value_network, separate_losses=False, **kwargs)
        self.actor_encoder_grad = actor_encoder_grad
        value_ids = {id(p) for p in self.value_network_params.values(True, True)}
        self.shared_keys: list[NestedKey] = [
            key
            for key, p in self.actor_network_params.items(True, True)
            if id(p) in value_ids and isinstance(p, torch.nn.Parameter)
        ]

    def _policy_loss_actor_params(self) -> TensorDictBase:
        """Actor parameters for the policy loss: shared entries detached unless actor_encoder_grad."""
        if self.actor_encoder_grad or not self.shared_keys:
            return self.actor_network_params
        shared = set(self.shared_keys)
        params = TensorDict()
        for key, value in self.actor_network_params.items(True, True):
            params.set(key, value.detach() if key in shared else value)
        return params

    def loss_actor(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        """-Q(s, mu(s)) with the critic fixed and, by default, the shared encoder fixed too."""
        weights = self._maybe_get_priority_weight(tensordict)
        td_copy = tensordict.select(*self.actor_in_keys, *self.value_exclusive_keys, strict=False).detach()
        with self._policy_loss_actor_params().to_module(self.actor_network, preserve_module_state=False):
            td_copy = self.actor_network(td_copy)
        with self._cached_detached_value_params.to_module(self.value_network, preserve_module_state=False):
            td_copy = self.value_network(td_copy)
        loss_actor = -td_copy.get(self.tensor_keys.state_action_value).squeeze(-1)
        loss_actor = self._reduce_loss(loss_actor, tensordict=tensordict, weights=weights)
        return loss_actor, {}
