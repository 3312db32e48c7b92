"""Target-side pieces of the DDPG-family update: a TD(0) target that skips the target networks when every
transition of the batch is terminal, and a fused soft target update.

Eq. 7-8: ``y = r + gamma * (1 - terminated) * Q'(s', mu'(s'))``. The paper's episodes are one attempt long
(T = 1), so ``terminated`` is always True and ``y = r`` exactly: running the target actor and target critic on
the terminal observation only to multiply their output by zero costs two encoder passes per update.
:class:`TerminalTD0Estimator` is TorchRL's ``TD0Estimator`` with that shortcut, taken only when the whole batch is
terminal; any batch with a non-terminal transition (T > 1) goes through the unchanged general path.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.objectives import DDPGLoss, SoftUpdate
from torchrl.objectives.value import TD0Estimator

__all__ = ["FusedSoftUpdate", "TerminalTD0Estimator", "use_terminal_td0"]


class TerminalTD0Estimator(TD0Estimator):
    """``TD0Estimator`` whose next-state value is zero, without a network pass, on all-terminal batches."""

    def value_estimate(
        self,
        tensordict: TensorDictBase,
        target_params: TensorDictBase | None = None,
        next_value: torch.Tensor | None = None,
        **kwargs,
    ) -> torch.Tensor:
        """The TD(0) target; the target networks run only if some transition is not terminal."""
        if next_value is None:
            done = tensordict.get(("next", self.tensor_keys.done))
            terminated = tensordict.get(("next", self.tensor_keys.terminated), default=done)
            if bool(terminated.all()):
                # (1 - terminated) = 0 everywhere: the estimate is the reward whatever the next value is.
                reward = tensordict.get(("next", self.tensor_keys.reward))
                next_value = torch.zeros_like(reward)
        return super().value_estimate(tensordict, target_params=target_params, next_value=next_value, **kwargs)


def use_terminal_td0(loss: DDPGLoss, gamma: float) -> DDPGLoss:
    """Give a DDPG-family loss the terminal-aware TD(0) target (same keys as ``loss.make_value_estimator``)."""
    keys = loss.tensor_keys
    estimator = TerminalTD0Estimator(gamma=gamma, value_network=loss.actor_critic)
    estimator.set_keys(value=keys.state_action_value, reward=keys.reward, done=keys.done, terminated=keys.terminated)
    loss.make_value_estimator(estimator)  # TorchRL's documented way to install an estimator instance
    return loss


class FusedSoftUpdate(SoftUpdate):
    """Eq. 9, ``theta' <- tau * theta + (1 - tau) * theta'``: one in-place foreach ``lerp_`` over every tensor.

    TorchRL's ``SoftUpdate`` lerps through ``.data`` views of each parameter TensorDict (building new TensorDicts on
    every call); this implements its ``_step`` hook with the same arithmetic, pairing tensors by key (a
    TensorDict-level ``lerp_`` pairs them by storage order, which differs between a loss's source and target
    TensorDicts).
    """

    @torch.no_grad()
    def _step(self, p_source: TensorDictBase, p_target: TensorDictBase) -> None:
        pairs = list(p_target.items(True, True))
        targets, sources = [t for _, t in pairs], [p_source.get(key) for key, _ in pairs]
        torch._foreach_lerp_(targets, sources, 1 - self.eps)  # one call for every tensor (PyTorch's foreach ops)
