"""The paper's grasp-strategy networks: a 1x1-conv crop encoder, a tanh actor head and a two-stream critic.

Paper, "Network design of the self-learning DDPG capture strategy" and "Optimization of the action value
function": the candidate crop goes through 1x1 convolutions with ReLU and 2x2 max pooling, then a fully
connected "transition" layer; the actor ends in tanh over (nx, ny, nz, nw, nh, ntheta); the critic passes the
encoder features and the action through 256-unit layers each, merges them into a 128-unit layer and one
output. The encoder is shared between actor and critic by default (the paper shares the convolutional
parameters).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import Bounded, Composite
from torchrl.modules import NormalParamExtractor, ProbabilisticActor, TanhNormal, ValueOperator

from pharmapick.validation import require_valid, setting

__all__ = [
    "NetworkConfig",
    "CropEncoder",
    "PointwiseConv",
    "MaxPool2x2",
    "PoolReLU",
    "ActorHead",
    "GraspActor",
    "GraspCritic",
    "observation_shape",
    "min_crop_side",
    "make_encoder",
    "make_actor",
    "make_critic",
    "make_sac_actor",
]


@dataclass
class NetworkConfig:
    """Network architecture, shared by all algorithms so comparisons are fair."""

    conv_channels: tuple[int, ...] = setting((8, 16, 32), ge=1)
    """Output widths of the 1x1 conv layers; each conv is followed by ReLU and a 2x2 max pool."""
    input_pool: int = setting(1, ge=1, power_of_two=True)
    """Max-pool kernel applied to the crop before the first conv (1 = none). Perception already max-pools each crop
    when it cuts it (``perception.crop_pool``, default 2: a 64 px crop reaches the networks and the replay buffer at
    32 px), which is the same computation done once per attempt instead of in every update."""
    feature_dim: int = setting(256, ge=1)
    """Width of the fully connected transition layer (the encoder's output features)."""
    actor_hidden: tuple[int, ...] = setting((128,), ge=1)
    """Hidden widths of the actor head between the transition layer and the tanh output."""
    actor_layer_norm: bool = True
    """LayerNorm after each actor-head hidden layer; lets one parameter-noise sigma suit every layer."""
    critic_feature_dim: int = setting(256, ge=1)
    """Width of the critic's image-feature stream (paper: 256)."""
    critic_action_dim: int = setting(256, ge=1)
    """Width of the critic's action stream (paper: 256)."""
    critic_merge_dim: int = setting(128, ge=1)
    """Width of the layer that merges both critic streams (paper: 128)."""
    shared_encoder: bool = True
    """Actor and critic use one encoder instance (paper's choice); False gives each its own encoder."""
    observation_key: str = "observation"
    """TensorDict key of the crop [*B, C, S, S]."""


def min_crop_side(cfg: NetworkConfig) -> int:
    """The smallest crop side (pixels, as it reaches the network) the encoder takes: its input pool, then a 2x2
    pool per conv layer, must leave at least one pixel."""
    return cfg.input_pool * 2 ** len(cfg.conv_channels)


def observation_shape(observation_spec: Composite, key: str = "observation") -> tuple[int, int, int]:
    """Return (C, H, W) of the crop from the env's observation spec."""
    shape = tuple(observation_spec[key].shape[-3:])
    if len(shape) != 3:
        raise ValueError(f"observation spec '{key}' must end in (C, H, W), got shape {tuple(shape)}")
    return shape  # type: ignore[return-value]


def _xavier_init(module: nn.Module) -> None:
    """Xavier-uniform weights and zero biases for every conv and linear layer (paper: Xavier)."""
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.Linear)):
            nn.init.xavier_uniform_(m.weight)
            if m.bias is not None:
                nn.init.zeros_(m.bias)


class PointwiseConv(nn.Conv2d):
    """A 1x1 convolution; channels-last input makes it a channel matmul on contiguous pixels (oneDNN's fast path)."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__(in_channels, out_channels, kernel_size=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Apply the 1x1 conv to [N, C, H, W] (any memory format; channels-last is the fast one)."""
        return F.conv2d(x, self.weight, self.bias)


def _max_pool_2x2_views(x: torch.Tensor) -> torch.Tensor:
    """2x2 max pool (stride 2, floor) as an elementwise max of four strided views: the fastest forward on CPU,
    but its backward (``where``/``masked_fill`` per view) is slow, so it is used only where no gradient is needed."""
    h, w = x.shape[-2] // 2 * 2, x.shape[-1] // 2 * 2
    x = x[..., :h, :w]
    top = torch.maximum(x[..., 0::2, 0::2], x[..., 0::2, 1::2])
    return torch.maximum(top, torch.maximum(x[..., 1::2, 0::2], x[..., 1::2, 1::2]))


class MaxPool2x2(nn.Module):
    """2x2 max pooling, stride 2 (floor): strided views without autograd, ``F.max_pool2d`` (index backward) with."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Halve H and W of [N, C, H, W]."""
        if x.requires_grad and torch.is_grad_enabled():
            return F.max_pool2d(x, 2)
        return _max_pool_2x2_views(x)


class PoolReLU(MaxPool2x2):
    """2x2 max pool then ReLU: equal to the paper's ReLU-then-pool (ReLU is monotone, so it commutes with max,
    gradients included) at a quarter of the ReLU work."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Halve H and W of [N, C, H, W] and clamp at zero."""
        return F.relu(super().forward(x))


class CropEncoder(nn.Module):
    """1x1 conv + ReLU + 2x2 max-pool blocks, then a fully connected ReLU transition layer.

    Runs channels-last (1x1 convs become contiguous channel matmuls). Inside :meth:`reuse_features`, a forward on
    the same observation tensor with the same parameter tensors returns the first call's features instead of
    recomputing them: DDPG's value loss, actor loss and the actor loss's critic all encode one batch with one
    shared encoder, and only the first pass needs doing (see :meth:`pharmapick.agents.base.Agent.update`).
    """

    def __init__(self, in_shape: tuple[int, int, int], cfg: NetworkConfig) -> None:
        super().__init__()
        require_valid(cfg, "network")
        c, h, w = in_shape
        if min(h, w) < min_crop_side(cfg):
            raise ValueError(
                f"crop {in_shape} too small for input_pool {cfg.input_pool} and {len(cfg.conv_channels)} pooling "
                f"stages: needs a side of at least {min_crop_side(cfg)} px"
            )
        layers: list[nn.Module] = []
        if cfg.input_pool > 1:
            k = cfg.input_pool
            layers += [MaxPool2x2() for _ in range(k.bit_length() - 1)]
            h, w = h // k, w // k
        for width in cfg.conv_channels:
            layers += [PointwiseConv(c, width), PoolReLU()]
            c, h, w = width, h // 2, w // 2
        self.conv = nn.Sequential(*layers)
        # The FC layer sees the pooled map's positions, which is how 1x1 convs can still localise the box.
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(c * h * w, cfg.feature_dim), nn.ReLU())
        self.in_shape = tuple(in_shape)
        self.out_dim = cfg.feature_dim
        self._reuse = False
        self._cache: dict[tuple, tuple[torch.Tensor, torch.Tensor]] = {}
        _xavier_init(self)

    @contextlib.contextmanager
    def reuse_features(self) -> Iterator[None]:
        """Within this block, encode each (observation, parameters) pair once. Pairs are told apart by tensor
        address, shape and strides (the block keeps each observation it encoded alive, so no other tensor takes its
        address); so only for code that does not step an optimiser or modify an observation or a weight in place
        inside the block (e.g. one loss forward)."""
        self._reuse, self._cache = True, {}
        try:
            yield
        finally:
            self._reuse, self._cache = False, {}

    def _weights(self) -> list[torch.Tensor]:
        # Attribute access, not .parameters(): TorchRL's functional calls (``to_module``) swap detached or target
        # tensors in as plain attributes.
        return [
            getattr(m, n) for m in self.modules() if isinstance(m, (nn.Conv2d, nn.Linear)) for n in ("weight", "bias")
        ]

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Map crops [*B, C, S, S] to features [*B, feature_dim]."""
        batch = obs.shape[:-3]
        if batch.numel() > 1 and all(st == 0 for st in obs.stride()[: len(batch)]):
            # One crop broadcast over the batch (an ``expand``ed tensor, e.g. the terminal-observation placeholder
            # of :func:`~pharmapick.training.replay.learner_batch`): encode it once. Gradients flow back
            # through the expand, summed over the batch, exactly as for B copies.
            return self.forward(obs[(0,) * len(batch)].unsqueeze(0))[0].expand(*batch, self.out_dim)
        if not self._reuse:
            return self._encode(obs).reshape(*batch, self.out_dim)
        weights = self._weights()
        key = (obs.data_ptr(), tuple(obs.shape), tuple(obs.stride()), tuple(p.data_ptr() for p in weights))
        need_grad = torch.is_grad_enabled() and any(p.requires_grad for p in weights)
        _, cached = self._cache.get(key, (None, None))
        if cached is not None and (cached.requires_grad or not need_grad):
            feats = cached if need_grad else cached.detach()
        else:
            feats = self._encode(obs)
            # The entry holds the observation: while it lives, no other tensor can take its address (and key).
            self._cache[key] = (obs, feats)
        return feats.reshape(*batch, self.out_dim)

    def _encode(self, obs: torch.Tensor) -> torch.Tensor:
        # Channels-last strides by permute + contiguous (``contiguous(memory_format=...)`` is not allowed under
        # vmap, which td3/sac critic ensembles run in).
        x = obs.reshape(-1, *obs.shape[-3:]).permute(0, 2, 3, 1).contiguous().permute(0, 3, 1, 2)
        return self.fc(self.conv(x))


class ActorHead(nn.Module):
    """Hidden layers (Linear, optional LayerNorm, ReLU) and a final linear layer of ``out_dim`` outputs."""

    def __init__(self, in_dim: int, out_dim: int, hidden: tuple[int, ...], layer_norm: bool) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        for width in hidden:
            layers.append(nn.Linear(in_dim, width))
            if layer_norm:
                layers.append(nn.LayerNorm(width))
            layers.append(nn.ReLU())
            in_dim = width
        layers.append(nn.Linear(in_dim, out_dim))
        self.net = nn.Sequential(*layers)
        _xavier_init(self)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """Map features to raw (pre-squash) outputs."""
        return self.net(features)


class GraspActor(nn.Module):
    """mu(s): encoder then head; ``squash`` applies the paper's tanh output to [-1, 1]; ``detach_features`` makes
    the encoder's features constants for the head, so no actor loss reaches the encoder (SAC-AE/DrQ's rule for an
    encoder shared with the critic)."""

    def __init__(self, encoder: CropEncoder, head: ActorHead, squash: bool = True, detach_features: bool = False):
        super().__init__()
        self.encoder = encoder
        self.head = head
        self.squash = squash
        self.detach_features = detach_features

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Return the action (or raw head outputs if ``squash`` is False)."""
        features = self.encoder(obs)
        return self.from_features(features.detach() if self.detach_features else features)

    def from_features(self, features: torch.Tensor) -> torch.Tensor:
        """Head only, on precomputed encoder features (lets candidate scoring encode once)."""
        out = self.head(features)
        return torch.tanh(out) if self.squash else out


class GraspCritic(nn.Module):
    """Q(s, a): features -> 256 and action -> 256, concatenated -> 128 -> 1 (paper's Q network)."""

    def __init__(self, encoder: CropEncoder, action_dim: int, cfg: NetworkConfig) -> None:
        super().__init__()
        self.encoder = encoder
        self.feature_stream = nn.Sequential(nn.Linear(encoder.out_dim, cfg.critic_feature_dim), nn.ReLU())
        self.action_stream = nn.Sequential(nn.Linear(action_dim, cfg.critic_action_dim), nn.ReLU())
        self.merge = nn.Sequential(
            nn.Linear(cfg.critic_feature_dim + cfg.critic_action_dim, cfg.critic_merge_dim),
            nn.ReLU(),
            nn.Linear(cfg.critic_merge_dim, 1),
        )
        # Only initialise the critic's own layers: a shared encoder was initialised once already.
        for part in (self.feature_stream, self.action_stream, self.merge):
            _xavier_init(part)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Return Q(s, a) with shape [*B, 1]."""
        return self.from_features(self.encoder(obs), action)

    def from_features(self, features: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Q from precomputed encoder features."""
        feats = self.feature_stream(features)
        return self.merge(torch.cat([feats, self.action_stream(action)], dim=-1))


def make_encoder(cfg: NetworkConfig, observation_spec: Composite) -> CropEncoder:
    """Build a crop encoder sized from the observation spec."""
    return CropEncoder(observation_shape(observation_spec, cfg.observation_key), cfg)


def _action_dim(action_spec: Bounded) -> int:
    return int(action_spec.shape[-1])


def make_actor(
    cfg: NetworkConfig,
    observation_spec: Composite,
    action_spec: Bounded,
    encoder: CropEncoder | None = None,
    detach_features: bool = False,
) -> TensorDictModule:
    """Deterministic actor ``observation -> action`` (DDPG, TD3, self_ddpg); see :class:`GraspActor`."""
    encoder = encoder if encoder is not None else make_encoder(cfg, observation_spec)
    head = ActorHead(encoder.out_dim, _action_dim(action_spec), cfg.actor_hidden, cfg.actor_layer_norm)
    actor = GraspActor(encoder, head, detach_features=detach_features)
    return TensorDictModule(actor, in_keys=[cfg.observation_key], out_keys=["action"])


def make_critic(
    cfg: NetworkConfig, observation_spec: Composite, action_spec: Bounded, encoder: CropEncoder | None = None
) -> ValueOperator:
    """Q network ``(observation, action) -> state_action_value``."""
    encoder = encoder if encoder is not None else make_encoder(cfg, observation_spec)
    return ValueOperator(
        GraspCritic(encoder, _action_dim(action_spec), cfg),
        in_keys=[cfg.observation_key, "action"],
        out_keys=["state_action_value"],
    )


def make_sac_actor(
    cfg: NetworkConfig, observation_spec: Composite, action_spec: Bounded, encoder: CropEncoder | None = None
) -> ProbabilisticActor:
    """TanhNormal stochastic actor over the same encoder/head design (SAC)."""
    encoder = encoder if encoder is not None else make_encoder(cfg, observation_spec)
    head = ActorHead(encoder.out_dim, 2 * _action_dim(action_spec), cfg.actor_hidden, cfg.actor_layer_norm)
    net = nn.Sequential(GraspActor(encoder, head, squash=False), NormalParamExtractor())
    module = TensorDictModule(net, in_keys=[cfg.observation_key], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
        return_log_prob=False,
    )
