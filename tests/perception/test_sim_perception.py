"""Perception on real PharmacyPick frames: detectors agree, drugs are identified, the stacked env is valid."""

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from pharmapick.envs import make_env
from pharmapick.envs.stack import make_perception_env
from pharmapick.perception.action_mapping import grasp_to_action
from pharmapick.perception.config import DetectorConfig, PerceptionConfig, drug_descriptors
from pharmapick.perception.detectors import ORACLE_EXACT, DepthDetector, Frame, OracleDetector
from pharmapick.perception.grasp_metrics import rect_iou
from pharmapick.seeding import stack_seeds
from pharmapick.sim.oracle import top_face_grasp


def _frame(td):
    return Frame.from_mapping({k: v.numpy() for k, v in td.items() if k != "outcome"})


def test_depth_and_oracle_detectors_agree_on_separated_boxes():
    env = make_env("multi_drug", seed=0)
    try:
        oracle = OracleDetector(error=ORACLE_EXACT)
        depth = DepthDetector(drug_descriptors(env.catalogue), table_from="geometry")
        ious, ids = [], []
        for _ in range(8):
            frame = _frame(env.reset())
            found = depth(frame)
            for a in oracle(frame):
                best = max(found, key=lambda b: rect_iou(a.box, b.box))
                ious.append(rect_iou(a.box, best.box))
                ids.append(best.drug == a.drug)
        assert len(ious) == 32
        assert min(ious) > 0.8
        assert np.mean(ids) >= 0.95  # drug identity from label colour + box size, no sim state
    finally:
        env.close()


@pytest.mark.parametrize("detector", ["oracle", "depth"])
def test_stacked_env_specs(detector):
    env = make_perception_env("multi_drug", seed=0, perception=PerceptionConfig(detector=DetectorConfig(detector)))
    try:
        check_env_specs(env)
        td = env.reset()
        assert td["observation"].shape == (8, 32, 32)  # 64 px cut, 2x2 max-pooled, RGB-D + 4 box-context channels
        assert td["candidate_mask"].any() and bool(td["perception_ok"])
        assert env.action_spec.shape == (6,)
    finally:
        env.close()


def test_oracle_action_through_the_action_mapping_succeeds():
    """world pose of the true top-face centre -> 6-d action in the chosen candidate -> env executes it."""
    cfg = PerceptionConfig(detector=DetectorConfig(centre_px=0.0, scale=0.0, angle_deg=0.0, miss_prob=0.0))
    env = make_perception_env("multi_drug", seed=3, perception=cfg)
    try:
        wins = 0
        for _ in range(5):
            td = env.reset()
            pose, _, _ = top_face_grasp(env.base_env.task)
            action = grasp_to_action(
                pose,
                td["candidate_box"].numpy(),
                td["depth"].numpy(),
                td["intrinsics"].numpy(),
                td["extrinsics"].numpy(),
            )
            td["action"] = torch.as_tensor(np.clip(action, -1, 1), dtype=torch.float32)
            wins += env.step(td)["next", "reward"].item() > 0
        assert wins >= 4
    finally:
        env.close()


def test_stack_seeds_the_detector_from_its_own_stream():
    """make_perception_env's detector seed reaches the detector and drives its error model."""
    env = make_perception_env(seed=9, base_env=make_env("multi_drug", seed=0))
    try:
        regions = env.transform[0]
        det_seed, sel_seed = stack_seeds(9)
        assert regions.detector.seed == det_seed and regions.seed == sel_seed
        td = env.reset()
        ref = OracleDetector(DetectorConfig().error_model(), seed=det_seed)
        ref.seed_episode(int(td["episode"]))
        expected = np.stack([d.to_array() for d in ref(_frame(td))])
        np.testing.assert_array_equal(td["detections"][: len(expected)].numpy(), expected)
        assert int(td["detection_mask"].sum()) == len(expected) >= 3
    finally:
        env.close()
