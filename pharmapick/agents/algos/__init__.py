"""The algorithms, one module each (ddpg, self_ddpg, td3, sac, redq), found and registered on import.

Adding an algorithm is one module here (a config dataclass subclassing
:class:`~pharmapick.agents.config.AlgoConfig`, with the algorithm's facts as class attributes: ``default_noise``,
``noises``, ``eval_network_choices``; and an :class:`~pharmapick.agents.base.Agent` subclass decorated with
:func:`~pharmapick.agents.base.register_algorithm`) and one ``conf/algo/<name>.yaml`` naming its schema node
(``defaults: [/schema/algo/<name>@_here_, _self_]``; :func:`~pharmapick.training.config.register_configs` stores
every registered config dataclass there).
"""

from __future__ import annotations

import importlib
import pkgutil
from dataclasses import replace
from typing import Any

from torchrl.data import Bounded, Composite

from pharmapick.agents.base import ALGORITHMS, Agent
from pharmapick.agents.config import AlgoConfig

for _module in pkgutil.iter_modules(__path__):
    importlib.import_module(f"{__name__}.{_module.name}")

__all__ = ["ALGORITHMS", "algo_config", "algorithm", "make_agent"]


def algorithm(name: str) -> type[Agent]:
    """The registered :class:`Agent` subclass called ``name`` (a one-line ValueError naming the valid ones)."""
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algo '{name}'; valid algos: {', '.join(sorted(ALGORITHMS))}")
    return ALGORITHMS[name]


def algo_config(name: str, **fields: Any) -> AlgoConfig:
    """``name``'s config dataclass with its defaults, overridden by ``fields``."""
    return replace(algorithm(name).config_class(), **fields)


def make_agent(cfg: AlgoConfig | str, observation_spec: Composite, action_spec: Bounded) -> Agent:
    """Build the agent ``cfg.name`` names (a name alone: its default config) on the env's specs."""
    cfg = algo_config(cfg) if isinstance(cfg, str) else cfg
    return algorithm(cfg.name)(cfg, observation_spec, action_spec)
