"""Faults inside an episode end that episode as a logged failure with its reason, and training goes on.

The run is assembled from train.py's own factories (env stack, agent, replay buffer, replay record and learner
batch); one fault is injected per attempt: exploded physics (a box's velocity at 1e9), a perception failure (the
detector sees nothing) and a grasp pose outside the workspace (a faulty action mapping).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from train_helpers import TINY

from pharmapick.sim.outcomes import REASONS
from pharmapick.training.config import compose_config
from pharmapick.training.factories import make_pick_env, make_training_agent
from pharmapick.training.replay import learner_batch, make_replay_buffer, replay_record

FAULTS = {1: "unstable_physics", 3: "perception_failed", 5: "out_of_workspace"}


class _BlindOnce:
    """A detector that sees nothing in the episodes it is told to fail, and what the real one sees otherwise."""

    def __init__(self, detector, fail: set[int]) -> None:
        self.detector, self.fail, self.episode = detector, fail, -1

    def seed_episode(self, episode: int) -> None:
        self.episode = episode
        if hasattr(self.detector, "seed_episode"):
            self.detector.seed_episode(episode)

    def __call__(self, frame):
        return [] if self.episode in self.fail else self.detector(frame)


@pytest.mark.filterwarnings("ignore:No target network updater")
def test_injected_faults_are_failed_episodes_and_training_goes_on(tmp_path):
    cfg = compose_config([o for o in TINY if not o.startswith("recording")] + ["env=single_drug"])
    torch.manual_seed(0)
    env = make_pick_env(cfg, seed=0)
    try:
        regions = next(t for t in env.transform if hasattr(t, "detector"))
        regions.detector = _BlindOnce(regions.detector, {k for k, r in FAULTS.items() if r == "perception_failed"})
        task = env.base_env.task
        # The action mapping clips every pose into the workspace, so only a mapping fault (a wrong calibration,
        # a bug) sends one outside: here it is moved 1 m off the table after the clip, for one attempt.
        mapping = next(t for t in env.transform if hasattr(t, "_map_frame"))
        map_frame = mapping._map_frame

        def off_table(obs):
            world, rect = map_frame(obs)
            return world + np.array([1.0, 0.0, 0.0, 0.0], np.float32), rect

        agent = make_training_agent(cfg, env)
        buffer = make_replay_buffer(cfg, str(tmp_path), seed=0)
        reasons, losses = [], []
        for attempt in range(8):
            td = env.reset()
            if FAULTS.get(attempt) == "unstable_physics":
                box = task.cell_model.box_qvel[0]
                task.sim.data.qvel[box : box + 3] = 1e9
            with torch.no_grad():
                td = agent.policy(td)
            mapping._map_frame = off_table if FAULTS.get(attempt) == "out_of_workspace" else map_frame
            td = env.step(td)
            reasons.append(REASONS[int(td["next", "outcome", "reason"])])
            buffer.extend(replay_record(td.unsqueeze(0)))
            if len(buffer) >= 4:
                sample = learner_batch(buffer.sample(4))
                metrics = agent.update(sample)
                losses.append(float(metrics["train/loss_value"]))
        for attempt, reason in FAULTS.items():
            assert reasons[attempt] == reason, reasons
        # each fault stays in its episode: the next attempt runs normally (the physics recovered, the detector sees)
        assert all(r not in FAULTS.values() for i, r in enumerate(reasons) if i not in FAULTS), reasons
        stored = buffer.storage[: len(buffer)]
        assert len(buffer) == 8 and torch.isfinite(stored["observation"].float()).all()
        assert stored["next", "reward"][list(FAULTS)].eq(-1).all()  # each fault is a failed attempt (-1)
        assert len(losses) == 5 and np.isfinite(losses).all() and agent.num_updates == 5
    finally:
        env.close()
