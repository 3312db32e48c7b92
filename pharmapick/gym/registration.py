"""The Gymnasium ids, registered when ``pharmapick`` is imported (gymnasium 1.x has no plugin entry points).

``import pharmapick; gymnasium.make("pharmapick/PharmacyPick-v0")``, or without the import
``gymnasium.make("pharmapick:pharmapick/PharmacyPick-v0")`` (gymnasium imports the module before the ``:``).
Entry points are strings, so registering imports neither torch nor the simulator.
"""

from __future__ import annotations

import gymnasium

#: Gymnasium id -> entry point (``module:class``).
ENV_IDS: dict[str, str] = {
    "pharmapick/PharmacyPick-v0": "pharmapick.gym.env:PharmacyPickGymEnv",
    "pharmapick/PharmacyPickCandidates-v0": "pharmapick.gym.env:PharmacyPickCandidatesGymEnv",
}


def register_envs() -> None:
    """Register every id once (re-importing the package does not re-register, so gymnasium does not warn)."""
    for env_id, entry_point in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point)
