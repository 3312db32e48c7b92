"""One learning step per call: ``update(agent, batch) -> metrics``.

Metric names (stable for a given algo/noise pair; values are detached 0-d tensors, so an update never waits on a
Python conversion; :func:`mean_metrics` averages a batch's updates into floats for the logger):

* every algo: ``train/loss_actor``, ``train/loss_value``, ``train/q_mean``, ``train/target_mean``,
  ``train/td_error``, ``train/actor_updated`` (1.0 if the actor stepped this call; td3 delays it, and then
  ``train/loss_actor`` repeats the last actor loss);
* sac: also ``train/loss_alpha``, ``train/alpha``, ``train/entropy``;
* gaussian/ou/adaptive_param noise: ``train/sigma``; adaptive_param: ``train/param_noise_distance``.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Iterator

import torch
from tensordict import TensorDictBase
from torchrl.modules import AdditiveGaussianModule, OrnsteinUhlenbeckProcessModule

from pharmapick.agents.candidates import q_value
from pharmapick.agents.factory import Agent
from pharmapick.exploration.param_noise import AdaptiveParameterNoise

__all__ = ["update", "mean_metrics", "reused_encodings"]

Metrics = dict[str, torch.Tensor]


def _step_noise(agent: Agent, batch: TensorDictBase) -> Metrics:
    """Adapt the exploration noise once per update (adaptive_param: Eq. 11-12 on ``batch``) and report sigma."""
    noise = agent.noise
    if isinstance(noise, AdaptiveParameterNoise):
        m = noise.step(batch)
        return {
            "train/sigma": torch.tensor(m["sigma"]),
            "train/param_noise_distance": torch.tensor(m["param_noise_distance"]),
        }
    if isinstance(noise, AdditiveGaussianModule):
        return {"train/sigma": noise.sigma.detach().clone()}
    if isinstance(noise, OrnsteinUhlenbeckProcessModule):
        return {"train/sigma": noise.eps.detach() * agent.cfg.noise.sigma}
    return {}


def _step(agent: Agent, names: tuple[str, ...], loss: torch.Tensor) -> None:
    """Zero, backprop and step the named optimisers (with optional grad clipping)."""
    opts = [agent.optimizers[n] for n in names]
    for opt in opts:
        opt.zero_grad(set_to_none=True)
    loss.backward()
    clip = agent.cfg.optim.grad_clip
    for opt in opts:
        if clip is not None:
            params = [p for g in opt.param_groups for p in g["params"]]
            torch.nn.utils.clip_grad_norm_(params, clip)
        opt.step()


def _value_metrics(pred: torch.Tensor, target: torch.Tensor) -> Metrics:
    pred, target = pred.detach(), target.detach()
    return {
        "train/q_mean": pred.mean(),
        "train/target_mean": target.mean(),
        "train/td_error": (pred - target).pow(2).mean(),
    }


@contextlib.contextmanager
def reused_encodings(agent: Agent) -> Iterator[None]:
    """Within the block, the actor's and critic's crop encoders encode each (batch, parameters) pair once
    (:meth:`~pharmapick.agents.networks.CropEncoder.reuse_features`); do not step an optimiser inside it."""
    mods = [getattr(agent.actor.module, "encoder", None), getattr(agent.critic.module, "encoder", None)]
    with contextlib.ExitStack() as stack:
        for encoder in {id(m): m for m in mods if m is not None}.values():
            stack.enter_context(encoder.reuse_features())
        yield


def _update_ddpg(agent: Agent, batch: TensorDictBase) -> Metrics:
    # DDPGLoss encodes the batch three times with the same parameters (value loss; actor loss's actor and its
    # detached critic): inside reuse_features the encoder does it once and hands out (detached) copies.
    # The noise adapts on the same pre-step actor (Eq. 11-12), so its clean pass is a reuse too; only the
    # perturbed probe is encoded again. Nothing inside the block steps an optimiser.
    with reused_encodings(agent):
        out = agent.loss(batch)
        noise_metrics = _step_noise(agent, batch)
    # One backward over both losses: the actor loss sees detached critic parameters, so each head only gets
    # its own loss's gradient; a shared encoder gets what the loss class lets through (see SelfDDPGLoss).
    _step(agent, ("critic", "actor"), out["loss_actor"] + out["loss_value"])
    agent.target_updater.step()
    return {
        "train/loss_actor": out["loss_actor"].detach(),
        "train/loss_value": out["loss_value"].detach(),
        "train/actor_updated": torch.ones(()),
        **_value_metrics(out["pred_value"], out["target_value"]),
        **noise_metrics,
    }


def _update_td3(agent: Agent, batch: TensorDictBase) -> Metrics:
    loss_value, meta = agent.loss.value_loss(batch)
    _step(agent, ("critic",), loss_value)
    actor_updated = agent.num_updates % agent.cfg.policy_delay == 0
    if actor_updated:
        # Delayed policy and target updates (Fujimoto et al. 2018), on the freshly stepped critics.
        loss_actor, _ = agent.loss.actor_loss(batch)
        _step(agent, ("actor",), loss_actor)
        agent.target_updater.step()
        agent.extra["last_loss_actor"] = float(loss_actor.detach())
    return {
        "train/loss_actor": torch.tensor(agent.extra.get("last_loss_actor", float("nan"))),
        "train/loss_value": loss_value.detach(),
        "train/actor_updated": torch.tensor(float(actor_updated)),
        **_value_metrics(meta["pred_value"], meta["target_value"].expand_as(meta["pred_value"])),
        **_step_noise(agent, batch),
    }


def _update_sac(agent: Agent, batch: TensorDictBase) -> Metrics:
    out = agent.loss(batch)
    names = ("critic", "actor", "alpha") if "alpha" in agent.optimizers else ("critic", "actor")
    # The actor loss reads detached critics and the alpha loss detached log-probs, so one backward is clean.
    _step(agent, names, out["loss_qvalue"] + out["loss_actor"] + out["loss_alpha"])
    agent.target_updater.step()
    with torch.no_grad():
        q = q_value(agent, batch)
    return {
        "train/loss_actor": out["loss_actor"].detach(),
        "train/loss_value": out["loss_qvalue"].detach(),
        "train/loss_alpha": out["loss_alpha"].detach(),
        "train/alpha": out["alpha"].detach(),
        "train/entropy": out["entropy"].detach(),
        "train/actor_updated": torch.ones(()),
        "train/q_mean": q.mean(),
        "train/target_mean": torch.tensor(float("nan")),  # SACLoss does not expose its soft target
        "train/td_error": batch.get("td_error").float().pow(2).mean(),
        **_step_noise(agent, batch),
    }


_UPDATES = {"ddpg": _update_ddpg, "self_ddpg": _update_ddpg, "td3": _update_td3, "sac": _update_sac}


def update(agent: Agent, batch: TensorDictBase) -> Metrics:
    """One gradient step per loss (td3: actor every ``policy_delay`` calls), target update, noise step."""
    metrics = _UPDATES[agent.algo](agent, batch)
    agent.num_updates += 1
    return metrics


def mean_metrics(updates: Iterable[Metrics]) -> dict[str, float]:
    """Average each metric over a batch's updates into a float (NaN where every update had NaN)."""
    updates = list(updates)
    keys = dict.fromkeys(k for m in updates for k in m)
    return {k: float(torch.stack([m[k].float() for m in updates if k in m]).nanmean()) for k in keys}
