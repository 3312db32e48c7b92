"""One learning step per call: ``update(agent, batch) -> metrics``.

Metric names (stable for a given algo/noise pair; all floats):

* every algo: ``train/loss_actor``, ``train/loss_value``, ``train/q_mean``, ``train/target_mean``,
  ``train/td_error``, ``train/actor_updated`` (1.0 if the actor stepped this call; td3 delays it, and then
  ``train/loss_actor`` repeats the last actor loss);
* sac: also ``train/loss_alpha``, ``train/alpha``, ``train/entropy``;
* gaussian/ou/adaptive_param noise: ``train/sigma``; adaptive_param: ``train/param_noise_distance``.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.modules import AdditiveGaussianModule, OrnsteinUhlenbeckProcessModule

from pharmapick.agents.candidates import q_value
from pharmapick.agents.factory import Agent
from pharmapick.exploration.param_noise import AdaptiveParameterNoise

__all__ = ["update"]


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


def _value_metrics(pred: torch.Tensor, target: torch.Tensor) -> dict[str, float]:
    return {
        "train/q_mean": float(pred.detach().mean()),
        "train/target_mean": float(target.detach().mean()),
        "train/td_error": float((pred - target).detach().pow(2).mean()),
    }


def _update_ddpg(agent: Agent, batch: TensorDictBase) -> dict[str, float]:
    out = agent.loss(batch)
    # One backward over both losses: the actor loss sees detached critic parameters, so each head only gets
    # its own loss's gradient; a shared encoder gets what the loss class lets through (see SelfDDPGLoss).
    _step(agent, ("critic", "actor"), out["loss_actor"] + out["loss_value"])
    agent.target_updater.step()
    return {
        "train/loss_actor": float(out["loss_actor"].detach()),
        "train/loss_value": float(out["loss_value"].detach()),
        "train/actor_updated": 1.0,
        **_value_metrics(out["pred_value"], out["target_value"]),
    }


def _update_td3(agent: Agent, batch: TensorDictBase) -> dict[str, float]:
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
        "train/loss_actor": float(agent.extra.get("last_loss_actor", float("nan"))),
        "train/loss_value": float(loss_value.detach()),
        "train/actor_updated": float(actor_updated),
        **_value_metrics(meta["pred_value"], meta["target_value"].expand_as(meta["pred_value"])),
    }


def _update_sac(agent: Agent, batch: TensorDictBase) -> dict[str, float]:
    out = agent.loss(batch)
    names = ("critic", "actor", "alpha") if "alpha" in agent.optimizers else ("critic", "actor")
    # The actor loss reads detached critics and the alpha loss detached log-probs, so one backward is clean.
    _step(agent, names, out["loss_qvalue"] + out["loss_actor"] + out["loss_alpha"])
    agent.target_updater.step()
    with torch.no_grad():
        q = q_value(agent, batch)
    return {
        "train/loss_actor": float(out["loss_actor"].detach()),
        "train/loss_value": float(out["loss_qvalue"].detach()),
        "train/loss_alpha": float(out["loss_alpha"].detach()),
        "train/alpha": float(out["alpha"]),
        "train/entropy": float(out["entropy"]),
        "train/actor_updated": 1.0,
        "train/q_mean": float(q.mean()),
        "train/target_mean": float("nan"),  # SACLoss does not expose its soft target
        "train/td_error": float(batch.get("td_error").float().pow(2).mean()),
    }


_UPDATES = {"ddpg": _update_ddpg, "self_ddpg": _update_ddpg, "td3": _update_td3, "sac": _update_sac}


def update(agent: Agent, batch: TensorDictBase) -> dict[str, float]:
    """One gradient step per loss (td3: actor every ``policy_delay`` calls), target update, noise step."""
    metrics = _UPDATES[agent.algo](agent, batch)
    noise = agent.noise
    if isinstance(noise, AdaptiveParameterNoise):
        noise_metrics = noise.step(batch)
        metrics["train/sigma"] = noise_metrics["sigma"]
        metrics["train/param_noise_distance"] = noise_metrics["param_noise_distance"]
    elif isinstance(noise, AdditiveGaussianModule):
        metrics["train/sigma"] = float(noise.sigma)
    elif isinstance(noise, OrnsteinUhlenbeckProcessModule):
        metrics["train/sigma"] = float(noise.eps) * agent.cfg.noise.sigma
    agent.num_updates += 1
    return metrics
