"""``gymnasium.Env`` over the TorchRL env stack of train.py: the same simulator, perception and action mapping.

Each env composes train.py's Hydra config (``scene``, ``robot``, ``detector``, ``seed`` and any further
``overrides``, e.g. ``["perception.crop_size=32"]``), builds the TorchRL stack with
:func:`~pharmapick.training.factories.make_pick_env` exactly as a training worker (v0) or the evaluation env
(Candidates-v0) does, and converts tensordicts to numpy. Nothing of the task is re-implemented here.

One episode is one grasp attempt (the paper's T = 1): ``reset`` shows a new scene, ``step`` executes the grasp and
always terminates, reward +1 (the requested drug lifted and held) or -1. ``info`` after a step: ``success``,
``reason`` (the outcome vocabulary of :mod:`pharmapick.sim.outcomes`), ``drug`` (requested), ``mispick``,
``lifted_drug`` ("" if none), ``grasp_pose`` (world x, y, z in metres and yaw in radians, float32 [4]),
``grasp_rect`` (the image rectangle cx, cy, w, h, theta), ``lift_height``, ``force``, ``tilt_deg``,
``held_mass_g`` and ``interlock`` (the mis-pick interlock's weighed mass and verdict, "" if it did not run),
``episode``.
The terminal observation is the TorchRL stack's own (perception skips terminal frames: zeros).

Seeding: scenes and perception noise are drawn from (seed, episode index), as in training. ``reset(seed=s)``
restarts the episode sequence of seed ``s``: episode e of the env is then episode e of
``make_pick_env(cfg, seed=s)``.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from tensordict import TensorDictBase
from torchrl.envs import TransformedEnv

from pharmapick.perception.selection import apply_selection
from pharmapick.perception.transforms import PerceptionStatus
from pharmapick.resources import config_dir
from pharmapick.sim.outcomes import REASONS
from pharmapick.training.command_line import check_overrides, group_options
from pharmapick.training.config import TrainConfig, compose_config
from pharmapick.training.episode_records import verdict_name
from pharmapick.training.factories import make_pick_env

#: gymnasium.make keyword -> the Hydra group whose options it takes. The scene's group is ``env``; the keyword is
#: ``scene`` because torchrl's ``GymEnv(id, env=...)`` takes ``env`` for a ready-made environment.
GROUP_KEYWORDS = {"scene": "env", "robot": "robot", "detector": "detector"}


def task_config(
    scene: str | None = None,
    robot: str | None = None,
    detector: str | None = None,
    seed: int | None = None,
    overrides: list[str] | tuple[str, ...] = (),
) -> TrainConfig:
    """train.py's config with these choices (None: the config's own default); a wrong one is a one-line error."""
    conf = config_dir()
    args = []
    for keyword, value in (("scene", scene), ("robot", robot), ("detector", detector)):
        if value is None:
            continue
        valid = group_options(conf, GROUP_KEYWORDS[keyword])
        if value not in valid:
            raise ValueError(f"{keyword}={value!r}: unknown option; valid: {', '.join(valid)}")
        args.append(f"{GROUP_KEYWORDS[keyword]}={value}")
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
            raise ValueError(f"seed={seed!r}: expected an integer")
        args.append(f"seed={int(seed)}")
    if isinstance(overrides, str):
        raise ValueError(f"overrides={overrides!r}: expected a list of key=value strings")
    args += list(overrides)
    msg = check_overrides(args, conf)
    if msg is not None:
        raise ValueError(msg)
    return compose_config(args, conf)


def _array(td: TensorDictBase, key, dtype) -> np.ndarray:
    """A fresh numpy copy (gymnasium's checker rejects observations that share memory between calls)."""
    return np.array(td.get(key).detach().cpu().numpy(), dtype=dtype, copy=True)


class _TaskGymEnv(gymnasium.Env):
    """What both variants share: the config, the TorchRL stack, seeding, the step's outcome and info."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}
    _evaluation = False  # make_pick_env(evaluation=True) keeps every candidate crop

    def __init__(
        self,
        scene: str | None = None,
        robot: str | None = None,
        detector: str | None = None,
        seed: int | None = None,
        overrides: list[str] | tuple[str, ...] = (),
        render_mode: str | None = None,
        **unknown: Any,
    ):
        if unknown:  # Python's own wording first: torchrl's GymEnv retries without the keywords it recognises there
            name, valid = sorted(unknown)[0], "scene, robot, detector, seed, overrides, render_mode"
            raise TypeError(
                f"{type(self).__name__}.__init__() got an unexpected keyword argument {name!r}; valid: {valid}"
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r}: valid: {', '.join(self.metadata['render_modes'])}")
        self.cfg = task_config(scene, robot, detector, seed, overrides)
        self.render_mode = render_mode
        self._seed = self.cfg.seed
        self.torchrl_env = self._build(self._seed)
        self.drug_names = list(self.torchrl_env.base_env.catalogue.names)
        spec = self.torchrl_env.action_spec  # the action mapping's: Bounded(-1, 1, (6,))
        self.grasp_space = spaces.Box(spec.space.low.numpy(), spec.space.high.numpy(), tuple(spec.shape), np.float32)
        self._td: TensorDictBase | None = None  # the observation being acted on; None once the attempt ran
        self._rgb: torch.Tensor | None = None  # the current scene's camera image (render)

    def _build(self, seed: int) -> TransformedEnv:
        return make_pick_env(self.cfg, seed=seed, evaluation=self._evaluation)

    # ------------------------------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """A new scene (the next episode of the seed's sequence; ``seed`` restarts the sequence of that seed)."""
        super().reset(seed=seed)
        if seed is not None:
            if int(seed) != self._seed:
                self.torchrl_env.close()
                self._seed = int(seed)
                self.torchrl_env = self._build(self._seed)
            self.torchrl_env.set_seed(self._seed)  # episode index back to 0; perception draws follow it
        self._td = self.torchrl_env.reset()
        self._rgb = self._td.get("rgb")
        return self._observation(self._td), self._reset_info(self._td)

    def step(self, action):
        """Execute one grasp attempt; the episode always terminates (T = 1)."""
        if self._td is None:
            raise RuntimeError("the episode is over (one grasp attempt per episode): call reset() first")
        td = self._act(self._td.copy(), action)
        self._td = None
        nxt = self.torchrl_env.step(td).get("next")
        reward = float(nxt.get("reward").item())
        terminated = bool(nxt.get("terminated").item())
        return self._observation(nxt), reward, terminated, False, self._step_info(nxt)

    def render(self):
        """The overhead camera's RGB image of the scene of the current (or just executed) attempt (uint8 [H, W, 3])."""
        if self.render_mode != "rgb_array" or self._rgb is None:
            return None
        return np.array(self._rgb.numpy(), dtype=np.uint8, copy=True)

    def close(self) -> None:
        if not self.torchrl_env.is_closed:
            self.torchrl_env.close()
        super().close()

    # ------------------------------------------------------------------------------------------ conversions
    def _continuous_action(self, action) -> torch.Tensor:
        a = np.asarray(action, dtype=np.float32)
        if a.shape != self.grasp_space.shape:
            raise ValueError(f"action of shape {a.shape}: expected {self.grasp_space.shape} in [-1, 1]")
        return torch.from_numpy(a.copy())

    def _act(self, td: TensorDictBase, action) -> TensorDictBase:
        td.set("action", self._continuous_action(action))
        return td

    def _common_observation(self, td: TensorDictBase) -> dict[str, Any]:
        return {
            "target_drug": np.int64(td.get("target_drug").item()),
            "perception_ok": _array(td, "perception_ok", np.int8),
        }

    def _common_spaces(self) -> dict[str, spaces.Space]:
        return {"target_drug": spaces.Discrete(len(self.drug_names)), "perception_ok": spaces.MultiBinary(1)}

    def _observation(self, td: TensorDictBase) -> dict[str, Any]:
        raise NotImplementedError

    def _reset_info(self, td: TensorDictBase) -> dict[str, Any]:
        mask = td.get("candidate_mask")
        return {
            "drug": self.drug_names[int(td.get("target_drug").item())],
            "episode": int(td.get("episode").item()),
            "perception": PerceptionStatus(int(td.get("perception_reason").item())).name.lower(),
            "candidates": int(mask.sum().item()),
        }

    def _step_info(self, nxt: TensorDictBase) -> dict[str, Any]:
        out = nxt.get("outcome")
        lifted = int(out.get("lifted_slot").item())
        lifted_drug = int(nxt.get("box_drug")[lifted].item()) if lifted >= 0 else -1
        return {
            "success": bool(out.get("success").item()),
            "reason": REASONS[int(out.get("reason").item())],
            "drug": self.drug_names[int(nxt.get("target_drug").item())],
            "mispick": bool(out.get("mispick").item()),
            "lifted_drug": self.drug_names[lifted_drug] if lifted_drug >= 0 else "",
            "grasp_pose": _array(nxt, "grasp_pose", np.float32),
            "grasp_rect": _array(nxt, "grasp_rect", np.float32),
            "lift_height": float(out.get("lift_height").item()),
            "force": float(out.get("force").item()),
            "tilt_deg": float(out.get("tilt_deg").item()),
            "held_mass_g": float(out.get("held_mass_g").item()),
            "interlock": verdict_name(int(out.get("interlock").item())),
            "episode": int(nxt.get("episode").item()),
        }


class PharmacyPickGymEnv(_TaskGymEnv):
    """``pharmapick/PharmacyPick-v0``: the paper's task as posed. Perception chooses one candidate region of the
    requested drug (``perception.selection``, as in training); the agent sees its crop and answers with the 6-d
    action in [-1, 1] (suction point, depth, footprint inside that candidate), which the action mapping turns into a
    world pose.

    observation (Dict): ``crop`` float32 [C, S, S] (RGB in [0, 1], height above the table in metres, and with
    ``perception.box_channels`` the four box-context channels), ``candidate_box`` float32 [5] (the crop's region in
    the image: cx, cy, w, h in pixels, theta in radians), ``target_drug`` Discrete(drugs), ``perception_ok``
    MultiBinary(1) (0: no candidate, the attempt fails as ``perception_failed`` whatever the action).
    action: Box(-1, 1, (6,), float32).
    """

    def __init__(self, **kwargs: Any):
        super().__init__(**kwargs)
        spec = self.torchrl_env.observation_spec
        inf = np.float32(np.inf)
        self.observation_space = spaces.Dict(
            {
                "crop": spaces.Box(-inf, inf, tuple(spec["observation"].shape), np.float32),
                "candidate_box": spaces.Box(-inf, inf, tuple(spec["candidate_box"].shape), np.float32),
                **self._common_spaces(),
            }
        )
        self.action_space = self.grasp_space

    def _observation(self, td: TensorDictBase) -> dict[str, Any]:
        return {
            "crop": _array(td, "observation", np.float32),
            "candidate_box": _array(td, "candidate_box", np.float32),
            **self._common_observation(td),
        }


class PharmacyPickCandidatesGymEnv(_TaskGymEnv):
    """``pharmapick/PharmacyPickCandidates-v0``: every candidate region in the observation, the choice of one beside
    the continuous action: the decision the paper's inference makes by critic argmax, left to the agent.

    observation (Dict): ``candidates`` float32 [K, C, S, S] (zero padded), ``candidate_boxes`` float32 [K, 5],
    ``candidate_mask`` MultiBinary(K) (1: a real candidate), ``target_drug``, ``perception_ok`` as in v0.
    action (Dict): ``candidate`` Discrete(K), ``grasp`` Box(-1, 1, (6,), float32). Choosing a padded candidate
    (mask 0) acts on an empty region: the attempt runs and fails.
    """

    _evaluation = True

    def __init__(self, **kwargs: Any):
        super().__init__(**kwargs)
        spec = self.torchrl_env.observation_spec
        k = spec["candidate_boxes"].shape[0]
        inf = np.float32(np.inf)
        self.observation_space = spaces.Dict(
            {
                "candidates": spaces.Box(-inf, inf, tuple(spec["candidates"].shape), np.float32),
                "candidate_boxes": spaces.Box(-inf, inf, tuple(spec["candidate_boxes"].shape), np.float32),
                "candidate_mask": spaces.MultiBinary(k),
                **self._common_spaces(),
            }
        )
        self.action_space = spaces.Dict({"candidate": spaces.Discrete(k), "grasp": self.grasp_space})

    def _act(self, td: TensorDictBase, action) -> TensorDictBase:
        index = int(action["candidate"])
        if not 0 <= index < self.action_space["candidate"].n:
            raise ValueError(f"candidate={index}: expected 0 <= candidate < {self.action_space['candidate'].n}")
        td = apply_selection(td, torch.tensor([index]))  # the chosen crop and box, as the evaluation policy does
        return super()._act(td, action["grasp"])

    def _observation(self, td: TensorDictBase) -> dict[str, Any]:
        return {
            "candidates": _array(td, "candidates", np.float32),
            "candidate_boxes": _array(td, "candidate_boxes", np.float32),
            "candidate_mask": _array(td, "candidate_mask", np.int8),
            **self._common_observation(td),
        }
