"""Adaptive parameter-space noise (the paper's Eq. 10-12, in the standard form of Plappert et al. 2017).

The paper's equations are missing from our text copy; we use the published standard form:

* Eq. 10, perturbation:  theta~ = theta + N(0, sigma^2 I), on every actor parameter except LayerNorm's
  (LayerNorm is what lets a single sigma suit every layer, so its gain/bias stay clean).
* Eq. 11, distance on a replay batch s:  d = sqrt(mean((mu_theta(s) - mu_theta~(s))^2)).
* Eq. 12, adaptation:  sigma <- alpha * sigma if d < delta else sigma / alpha, clipped to [sigma_min,
  sigma_max], with delta = ``target_std`` (the paper: "the threshold is set as the standard deviation").

Used like :class:`torchrl.modules.AdditiveGaussianModule`, after the clean actor in a
``TensorDictSequential``: the actor writes the clean action, and under ``ExplorationType.RANDOM`` this module
overwrites it with the perturbed actor's action. Under any other exploration type (DETERMINISTIC, MODE, MEAN,
or none set) it is the identity, so evaluation uses the clean actor.

Multi-process collectors: the perturbed actor is a registered submodule whose weights are ordinary parameters
(``requires_grad=False``) and ``sigma`` is a buffer, so ``TensorDict.from_module(policy)`` -- what TorchRL's
weight sync sends on ``collector.update_policy_weights_()`` -- carries the clean weights, the perturbed
weights and sigma. Workers also resample locally at episode starts from their synced clean weights and synced
sigma. In a collection worker (one that entered a :class:`~pharmapick.seeding.WorkerStream`), the copy draws from
its own generator stream of each episode, derived from (this module's seed, worker index, episode), and acts with a
private copy of the perturbed actor: the registered one lives in shared memory under a multi-process
collector, and every worker writing its own perturbation into it would race.
"""

from __future__ import annotations

import copy

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from tensordict.utils import NestedKey
from torch import nn
from torchrl.envs.utils import ExplorationType, exploration_type

from pharmapick.seeding import WorkerStream, worker_stream

__all__ = ["AdaptiveParameterNoise", "ParameterNoisePolicy", "unperturbed_parameter_names"]

# Normalisation layers keep their affine parameters clean (Plappert et al.: LayerNorm is not perturbed).
_NORM_TYPES = (nn.LayerNorm, nn.GroupNorm, nn.modules.batchnorm._NormBase)


def unperturbed_parameter_names(module: nn.Module) -> set[str]:
    """Names of parameters belonging to normalisation layers, which are never perturbed."""
    names: set[str] = set()
    for mod_name, mod in module.named_modules():
        if isinstance(mod, _NORM_TYPES):
            prefix = f"{mod_name}." if mod_name else ""
            names.update(prefix + p for p, _ in mod.named_parameters(recurse=False))
    return names


class AdaptiveParameterNoise(TensorDictModuleBase):
    """Parameter-space exploration with a sigma adapted to a target action-space distance.

    The settings have no defaults here: :class:`~pharmapick.exploration.noise.NoiseConfig` holds them (its
    ``param_*`` fields and ``seed``), and its ``adaptive_param`` builder passes them in."""

    def __init__(
        self,
        actor: TensorDictModule,
        *,
        sigma_init: float,
        target_std: float,
        alpha: float,
        sigma_min: float,
        sigma_max: float,
        resample_every: int | None,
        adapt_every: int,
        seed: int | None,
        resample_on_episode_start: bool = True,
        action_key: NestedKey = "action",
        is_init_key: NestedKey = "is_init",
    ) -> None:
        if alpha <= 1.0:
            raise ValueError(f"alpha must be > 1 so sigma can grow and shrink, got {alpha}")
        if not 0.0 < sigma_min <= sigma_init <= sigma_max:
            raise ValueError(
                f"need 0 < sigma_min <= sigma_init <= sigma_max, got {sigma_min}, {sigma_init}, {sigma_max}"
            )
        if adapt_every < 1 or (resample_every is not None and resample_every < 1):
            raise ValueError("adapt_every and resample_every must be >= 1")
        super().__init__()
        self.in_keys = list(actor.in_keys)
        self.out_keys = [action_key]
        self.action_key = action_key
        self.is_init_key = is_init_key
        self.target_std = float(target_std)
        self.alpha = float(alpha)
        self.sigma_min = float(sigma_min)
        self.sigma_max = float(sigma_max)
        self.resample_on_episode_start = resample_on_episode_start
        self.resample_every = resample_every
        self.adapt_every = adapt_every
        # The clean actor is referenced, not registered: its weights belong to the policy and the loss, and
        # registering it would duplicate them in this module's state_dict.
        self.__dict__["_clean_actor"] = actor
        self.perturbed_actor = copy.deepcopy(actor).requires_grad_(False)
        # A second, unregistered copy for measuring d (Eq. 11): not in the state_dict nor in the weights synced
        # to workers, and overwritten on every measurement.
        self.__dict__["_probe"] = copy.deepcopy(self.perturbed_actor)
        self._frozen = unperturbed_parameter_names(actor)
        self.register_buffer("_sigma", torch.tensor(float(sigma_init), dtype=torch.float64))
        self.register_buffer("last_distance", torch.tensor(float("nan"), dtype=torch.float64))
        self._generator = torch.Generator(device="cpu")
        self.seed(int(torch.randint(0, 2**62, (1,)).item()) if seed is None else seed)
        self._steps = 0  # forward calls under RANDOM exploration
        self._updates = 0  # calls of step()
        self._has_sample = False
        self._stream: WorkerStream | None = None  # the worker stream this copy draws from (None: its own seed)

    @property
    def actor(self) -> TensorDictModule:
        """The clean actor mu_theta."""
        return self._clean_actor

    @property
    def sigma(self) -> float:
        """Current parameter-noise standard deviation."""
        return float(self._sigma)

    def seed(self, seed: int) -> None:
        """Seed this module's perturbation generator."""
        self._seed = int(seed)
        self._generator.manual_seed(self._seed)

    @property
    def acting_actor(self) -> TensorDictModule:
        """The perturbed actor that acts: the registered one, or a worker's private copy (see the module doc)."""
        return self.__dict__.get("_acting", self.perturbed_actor)

    def _follow_worker_stream(self) -> None:
        """In a collection worker: a private acting copy once, and the worker's generator stream of the episode
        whenever it moves on (:func:`~pharmapick.seeding.begin_worker_episode`), drawing a fresh perturbation."""
        stream = worker_stream()
        if stream is None or stream == self._stream:
            return
        if "_acting" not in self.__dict__:
            self.__dict__["_acting"] = copy.deepcopy(self.perturbed_actor)  # a deep copy owns fresh, unshared storage
        self._stream = stream
        self._generator.manual_seed(stream.seed_for(self._seed))
        self._has_sample = False

    def _plan(self, target: nn.Module) -> tuple[list, list, int]:
        """(clean, target) tensor pairs to perturb and to copy, and the perturbed element count, for ``target``.

        Built once per target module: parameters are loaded and synced in place (``load_state_dict``, TorchRL's
        weight updates), so the pairs stay valid, and acting (one perturbation per grasp attempt) skips the
        module-tree walks."""
        plan = self.__dict__.setdefault("_plans", {}).get(id(target))
        if plan is None or plan[3] is not target:
            clean = dict(self.actor.named_parameters())
            noisy, copied = [], []
            for name, param in target.named_parameters():
                (copied if name in self._frozen else noisy).append((clean[name], param))
            clean_buffers = dict(self.actor.named_buffers())
            copied += [(clean_buffers[name], buf) for name, buf in target.named_buffers()]
            plan = (noisy, copied, sum(src.numel() for src, _ in noisy), target)
            self.__dict__["_plans"][id(target)] = plan
        return plan[:3]

    @torch.no_grad()
    def _perturb_into(self, target: nn.Module, sigma: float) -> None:
        """Write theta + N(0, sigma^2) into ``target``'s parameters (normalisation layers copied clean)."""
        noisy, copied, total = self._plan(target)
        # One draw for every perturbed parameter (in named_parameters order), then split: fewer RNG calls.
        flat = torch.randn(total, generator=self._generator, dtype=torch.float32)
        offset = 0
        for src, param in noisy:
            noise = flat[offset : offset + src.numel()].view(src.shape).to(device=src.device, dtype=src.dtype)
            offset += src.numel()
            torch.add(src, noise, alpha=sigma, out=param)
        for src, dst in copied:
            dst.copy_(src)

    def resample(self) -> None:
        """Draw a fresh perturbation of the current clean actor with the current sigma."""
        self._perturb_into(self.acting_actor, self.sigma)
        self._has_sample = True

    def _episode_started(self, tensordict: TensorDictBase) -> bool:
        is_init = tensordict.get(self.is_init_key, None)
        return is_init is not None and bool(is_init.any())

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Under RANDOM exploration, replace the action with the perturbed actor's action."""
        if exploration_type() is not ExplorationType.RANDOM:
            return tensordict
        self._follow_worker_stream()
        due = not self._has_sample
        due |= self.resample_on_episode_start and self._episode_started(tensordict)
        due |= self.resample_every is not None and self._steps % self.resample_every == 0
        if due:
            self.resample()
        self._steps += 1
        with torch.no_grad():
            out = self.acting_actor(tensordict.select(*self.actor.in_keys).copy())
        tensordict.set(self.action_key, out.get(self.action_key).clamp(-1.0, 1.0))
        return tensordict

    def adapt(self, distance: float) -> float:
        """Eq. 12: grow sigma by alpha if ``distance`` < target_std, else shrink it; clip; return it."""
        sigma = self.sigma * self.alpha if distance < self.target_std else self.sigma / self.alpha
        sigma = min(max(sigma, self.sigma_min), self.sigma_max)
        self._sigma.fill_(sigma)
        return sigma

    @torch.no_grad()
    def distance(self, batch: TensorDictBase) -> float:
        """Eq. 11: RMS action distance between mu_theta and a fresh mu_theta~ (current sigma) on ``batch``."""
        # A fresh perturbation of the *current* clean weights (as OpenAI baselines does): the acting copy may
        # be stale, and measuring on it would not reflect what sigma does now.
        probe = self._probe
        self._perturb_into(probe, self.sigma)
        obs = batch.select(*self.actor.in_keys)
        clean = self.actor(obs.copy()).get(self.action_key)
        noisy = probe(obs.copy()).get(self.action_key)
        d = float((clean - noisy).pow(2).mean().sqrt())
        self.last_distance.fill_(d)
        return d

    def step(self, batch: TensorDictBase) -> dict[str, float]:
        """Trainer hook, call once per gradient update: every ``adapt_every`` calls, measure d and adapt."""
        self._updates += 1
        if self._updates % self.adapt_every == 0:
            self.adapt(self.distance(batch))
        return {"sigma": self.sigma, "param_noise_distance": float(self.last_distance)}

    def get_extra_state(self) -> dict:
        """Generator state and counters, so a resumed run draws the same perturbations."""
        return {
            "rng_state": self._generator.get_state(),
            "steps": self._steps,
            "updates": self._updates,
            "has_sample": self._has_sample,
        }

    def set_extra_state(self, state: dict) -> None:
        """Restore what :meth:`get_extra_state` saved."""
        self._generator.set_state(state["rng_state"])
        self._steps = int(state["steps"])
        self._updates = int(state["updates"])
        self._has_sample = bool(state["has_sample"])


class ParameterNoisePolicy(TensorDictSequential):
    """The exploration policy of parameter noise: ``TensorDictSequential(actor, noise)``, the same modules and
    weights (so TorchRL's weight sync and a deep copy see what they would see), except that under RANDOM
    exploration, where the noise module replaces the clean action with the perturbed actor's, the clean actor's
    pass, whose output nothing reads, is skipped. Under any other exploration type both run, and the noise
    module is the identity."""

    def __init__(self, actor: TensorDictModule, noise: AdaptiveParameterNoise) -> None:
        super().__init__(actor, noise)

    def forward(self, *args, **kwargs):
        """Under RANDOM exploration the noise module alone (on a tensordict); otherwise the sequence."""
        if exploration_type() is ExplorationType.RANDOM and len(args) == 1 and not kwargs:
            if isinstance(args[0], TensorDictBase):
                return self.module[1](args[0])
        return super().forward(*args, **kwargs)
