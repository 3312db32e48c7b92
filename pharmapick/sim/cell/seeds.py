"""The task's random streams: each episode's scene, and its per-purpose and per-cell streams, from the seed alone.

Episode e's scene (drugs, poses, target) is drawn from ``default_rng([seed, e])``: it depends only on the seed and
the episode index, so setting :attr:`EpisodeSeeds.episode_index` reproduces any episode (exact resume).
"""

from __future__ import annotations

import numpy as np

STREAMS = {"interlock": 1, "randomization": 2, "stock": 3, "code_sensor": 4, "request": 5, "faults": 6}
"""Per-episode random streams besides the scene's (see :meth:`EpisodeSeeds.episode_generator`)."""
CELL_KEY = 0xCE11
"""The per-seed cell streams are ``[seed, CELL_KEY, k]``: a scene's is ``[seed, episode]`` and an episode's streams
``[seed, episode, purpose]``, so no episode index reaches them (numpy treats ``[s, 3]`` and ``[s, 3, 0]`` alike)."""
CELL_STREAMS = {"cell": 1, "calibration_sensor": 2}
"""The per-seed cell streams: the cell's draws (camera mounting, light fixtures, table) and the camera's noise on the
calibration views."""


class EpisodeSeeds:
    """The seed, the next episode's index and the current one's: every random stream of the task derives from them."""

    def __init__(self, seed: int | None) -> None:
        self.base_seed = 0
        self.episode_index = 0
        """The index of the episode the next reset sets up."""
        self.current_episode = 0
        """The index of the episode the last reset set up."""
        self.reseed(seed)

    def reseed(self, seed: int | None) -> None:
        """Take a new seed (None: fresh entropy) and restart the episode count."""
        self.base_seed = int(np.random.SeedSequence(seed).entropy % (2**63)) if seed is None else int(seed)
        self.episode_index = 0

    def next_scene(self) -> np.random.Generator:
        """Start the next episode: its scene generator; the episode index moves on."""
        self.current_episode = self.episode_index
        rng = np.random.default_rng([self.base_seed, self.episode_index])
        self.episode_index += 1
        return rng

    def episode_generator(self, purpose: str, *more: int) -> np.random.Generator:
        """A random generator for one purpose (:data:`STREAMS`; ``interlock``: the load cell's noise) in the current
        episode, from (seed, episode index, purpose, ``more``) only: a resumed run draws what an uninterrupted one
        would."""
        return np.random.default_rng([self.base_seed, self.current_episode, STREAMS[purpose], *more])

    def cell_generator(self, purpose: str = "cell") -> np.random.Generator:
        """The generator of this seed's cell (:data:`CELL_STREAMS`): fixed per seed, whatever the episode."""
        return np.random.default_rng([self.base_seed, CELL_KEY, CELL_STREAMS[purpose]])
