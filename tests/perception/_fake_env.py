"""A stand-in for the simulation's TorchRL env that follows its data contract (single-step grasp episodes)."""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from pharmapick.perception.camera import TopDownCamera
from pharmapick.perception.grasp_metrics import suction_point_success, world_top_face_rect
from pharmapick.perception.synthetic import default_catalogue, random_scene, render_scene

N_SLOTS = 4
CAMERA = TopDownCamera(cam_z=0.5)


class FakePharmacyEnv(EnvBase):
    """Renders random 4-box scenes; reward 1 when the grasp point is in the target's central top face."""

    def __init__(self, seed: int = 0, corrupt_depth: bool = False):
        super().__init__(batch_size=torch.Size([]))
        self.catalogue = default_catalogue()
        self.rng = np.random.default_rng(seed)
        self.corrupt_depth = corrupt_depth
        H, W = CAMERA.height, CAMERA.width
        f32 = torch.float32
        self.observation_spec = Composite(
            rgb=Bounded(0, 255, shape=(H, W, 3), dtype=torch.uint8),
            depth=Unbounded(shape=(H, W, 1), dtype=f32),
            segmentation=Bounded(0, N_SLOTS, shape=(H, W, 1), dtype=torch.int64),
            intrinsics=Unbounded(shape=(3, 3), dtype=f32),
            extrinsics=Unbounded(shape=(4, 4), dtype=f32),
            table_height=Unbounded(shape=(1,), dtype=f32),
            target_slot=Categorical(N_SLOTS, shape=(1,), dtype=torch.int64),
            target_drug=Bounded(-1, len(self.catalogue) - 1, shape=(1,), dtype=torch.int64),
            box_drug=Bounded(-1, len(self.catalogue) - 1, shape=(N_SLOTS,), dtype=torch.int64),
            box_pose=Unbounded(shape=(N_SLOTS, 7), dtype=f32),
            box_size=Unbounded(shape=(N_SLOTS, 3), dtype=f32),
        )
        self.action_spec = Bounded(
            low=torch.tensor([-0.3, -0.3, 0.0, -np.pi]), high=torch.tensor([0.3, 0.3, 0.3, np.pi]), shape=(4,)
        )
        self.reward_spec = Unbounded(shape=(1,), dtype=f32)
        self._obs: dict[str, np.ndarray] = {}

    def _observe(self) -> TensorDict:
        boxes: list = []
        while len(boxes) < N_SLOTS:
            boxes = random_scene(self.rng, self.catalogue, N_SLOTS)
        self._obs = render_scene(boxes, self.catalogue, CAMERA, target_slot=int(self.rng.integers(len(boxes))))
        if self.corrupt_depth:
            self._obs["depth"][:] = np.nan
        return TensorDict({k: torch.as_tensor(v) for k, v in self._obs.items()}, batch_size=[])

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        return self._observe()

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        pose = tensordict["action"].numpy()
        slot = int(self._obs["target_slot"][0])
        face = world_top_face_rect(self._obs["box_pose"][slot], self._obs["box_size"][slot])
        ok = bool(suction_point_success(pose[:2], face))
        out = self._observe()
        out.set("reward", torch.tensor([float(ok)]))
        out.set("done", torch.tensor([True]))
        out.set("terminated", torch.tensor([True]))
        return out

    def _set_seed(self, seed: int | None) -> None:
        self.rng = np.random.default_rng(seed)
