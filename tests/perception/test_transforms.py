"""CandidateRegions and GraspActionMapping on a stand-in env following the contract and on TensorDicts."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.utils import check_env_specs

from pharmapick.perception.action_mapping import action_to_grasp, grasp_to_action
from pharmapick.perception.config import PerceptionConfig
from pharmapick.perception.detectors import ORACLE_EXACT, DepthDetector, Frame, OracleDetector, OracleErrorModel
from pharmapick.perception.grasp_metrics import quat_to_yaw
from pharmapick.perception.selection import apply_selection
from pharmapick.perception.synthetic import default_catalogue, random_scene, render_scene
from pharmapick.perception.transforms import CandidateRegions, GraspActionMapping, PerceptionStatus

from ._fake_env import CAMERA, FakePharmacyEnv

KMAX, S = 32, 32


PLAIN = PerceptionConfig(crop_size=S, crop_pool=1, box_channels=False, max_candidates=KMAX)
"""Uncut S-pixel crops without the box context, a candidate every 10 px, up to KMAX of them."""


def _regions(detector, **kwargs) -> CandidateRegions:
    return PLAIN.candidate_regions(detector, with_image=True, **kwargs)


def make_env(detector=None, seed=0, **kwargs):
    regions = _regions(detector or OracleDetector(OracleErrorModel(), seed=seed), seed=seed)
    return TransformedEnv(FakePharmacyEnv(seed=seed, **kwargs), Compose(regions, GraspActionMapping()))


def synthetic_td(seed: int, batch: int = 2) -> TensorDict:
    catalogue = default_catalogue()
    rng = np.random.default_rng(seed)
    frames = [render_scene(random_scene(rng, catalogue, 4), catalogue, CAMERA) for _ in range(batch)]
    return TensorDict({k: torch.as_tensor(np.stack([f[k] for f in frames])) for k in frames[0]}, batch_size=[batch])


@pytest.mark.parametrize("detector", ["oracle", "depth"])
def test_check_env_specs(detector):
    det = DepthDetector(default_catalogue()) if detector == "depth" else None
    env = make_env(det)
    check_env_specs(env, seed=0)
    assert env.action_spec.shape == (6,)
    assert env.action_spec.space.low.min() == -1 and env.action_spec.space.high.max() == 1


def test_rollout_writes_keys_and_world_pose():
    env = make_env()
    td = env.rollout(3, break_when_any_done=False)
    assert td["candidates"].shape == (3, KMAX, 4, S, S)
    assert td["observation"].shape == (3, 4, S, S) and td["image"].shape == (3, 4, 256, 256)
    assert td["perception_ok"].all() and (td["perception_reason"] == PerceptionStatus.OK).all()
    k = td["candidate_mask"].sum(-1)
    assert (k > 4).all() and (td["candidate_index"][:, 0] < k).all()
    idx = td["candidate_index"][:, 0]
    assert torch.equal(td["observation"], td["candidates"][torch.arange(3), idx])
    assert torch.equal(td["candidate_box"], td["candidate_boxes"][torch.arange(3), idx])
    assert td["action"].shape == (3, 6)
    assert td["next", "grasp_pose"].shape == (3, 4)
    for i in range(3):
        expected = action_to_grasp(
            td["action"][i].numpy(),
            td["candidate_box"][i].numpy(),
            td["depth"][i].numpy(),
            td["intrinsics"][i].numpy(),
            td["extrinsics"][i].numpy(),
            face=td["target_face"][i].numpy(),  # a random action off the pack's visible face moves onto it
        ).world
        low, high = env.base_env.action_spec.space.low.numpy(), env.base_env.action_spec.space.high.numpy()
        np.testing.assert_allclose(td["next", "grasp_pose"][i].numpy(), np.clip(expected, low, high), atol=1e-5)


def test_oracle_label_action_grasps_the_target():
    env = make_env(OracleDetector(ORACLE_EXACT))
    td = env.reset()
    slot = td["target_slot"].item()
    centre = td["box_pose"][slot, :3].numpy().copy()
    centre[2] += td["box_size"][slot, 2].item() / 2  # top face centre
    yaw = quat_to_yaw(td["box_pose"][slot, 3:].numpy())
    k = td["candidate_mask"].sum().item()
    boxes = td["candidate_boxes"][:k].numpy()
    args = (td["depth"].numpy(), td["intrinsics"].numpy(), td["extrinsics"].numpy())
    actions = grasp_to_action(np.r_[centre, yaw][None].repeat(k, 0), boxes, *args)
    inside = np.flatnonzero(np.abs(actions).max(axis=1) <= 1.0)
    assert len(inside) >= k // 2  # Eq. 2 sizing: most candidates reach the centre
    apply_selection(td, torch.tensor(int(inside[0])))
    td["action"] = torch.as_tensor(actions[inside[0]], dtype=torch.float32)
    out = env.step(td)
    np.testing.assert_allclose(out["next", "grasp_pose"][:3].numpy(), centre, atol=1e-3)
    assert out["next", "reward"].item() == 1.0


def test_batched_tensordict_and_seeded_selection():
    td = synthetic_td(0)
    a = _regions(OracleDetector(ORACLE_EXACT), seed=5)(td.clone())
    b = _regions(OracleDetector(ORACLE_EXACT), seed=5)(td.clone())
    assert a["candidates"].shape == (2, KMAX, 4, S, S) and a["detections"].shape == (2, 16, 8)
    assert torch.equal(a["candidate_index"], b["candidate_index"])
    assert a["detection_mask"].sum(-1).tolist() == [4, 4]
    first = _regions(OracleDetector(ORACLE_EXACT), selection="first")(td.clone())
    assert first["candidate_index"].eq(0).all()
    target = a["target_box"]
    slot = td["target_slot"][:, 0]
    det = a["detections"][torch.arange(2), slot]
    assert torch.allclose(target, det[:, :5])


def test_nan_depth_fails_with_reason():
    env = make_env(corrupt_depth=True)
    td = env.reset()
    assert not td["perception_ok"].item()
    assert td["perception_reason"].item() == PerceptionStatus.NO_DEPTH
    assert not td["candidate_mask"].any()
    out = env.rand_step(td)
    assert torch.isfinite(out["next", "grasp_pose"]).all()  # falls back to the workspace centre


def test_missing_drug_fails_with_reason():
    td = synthetic_td(1, batch=1)
    td["target_drug"][:] = 5 if 5 not in td["box_drug"] else -7
    out = _regions(OracleDetector(ORACLE_EXACT))(td)
    assert out["perception_reason"].item() == PerceptionStatus.TARGET_NOT_DETECTED
    assert not out["candidate_mask"].any() and not out["perception_ok"].any()
    td["segmentation"][:] = 0
    out = _regions(OracleDetector(ORACLE_EXACT))(td)
    assert out["perception_reason"].item() == PerceptionStatus.NO_DETECTIONS


def test_bad_selection_name():
    with pytest.raises(ValueError, match="'random' or 'first'"):
        _regions(OracleDetector(), selection="critic")


def test_detector_noise_comes_from_the_detector_seed():
    """The selection seed fixed, the detector's own seed decides its error draws, per episode and reproducibly."""
    td = synthetic_td(0, batch=1)
    td["episode"] = torch.tensor([[3]])
    err = OracleErrorModel(miss_prob=0.0)

    def detections(det_seed: int) -> torch.Tensor:
        regions = _regions(OracleDetector(err, seed=det_seed), seed=5)
        return regions(td.clone())["detections"][0, :4]

    a, again, b = detections(1), detections(1), detections(2)
    assert torch.equal(a, again)
    assert (a[:, :2] - b[:, :2]).abs().max() > 0.5  # centre jitter (1.5 px std) drawn from another stream
    exact = _regions(OracleDetector(ORACLE_EXACT))(td.clone())
    jitter = (a[:, :2] - exact["detections"][0, :4, :2]).numpy()
    assert 0.3 < jitter.std() < 3.0  # ~1.5 px per axis
    # an episode's draws depend on (detector seed, episode index) only
    ref = OracleDetector(err, seed=1)
    ref.seed_episode(3)
    frame = Frame.from_mapping({k: v[0] for k, v in td.items()})
    np.testing.assert_array_equal(a.numpy(), np.stack([d.to_array() for d in ref(frame)]))
