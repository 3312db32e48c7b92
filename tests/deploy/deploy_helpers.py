"""The deploy tests' helpers, under a name of their own ('conftest' names another folder's too when xdist
collects several: import these from here, not from conftest)."""

import numpy as np
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

FRAME_KEYS = ("rgb", "depth", "intrinsics", "extrinsics", "table_height", "target_drug")


def render_frames(config: dict, n: int, seed: int, policy=None) -> list[dict]:
    """``n`` frames (numpy arrays under the env's keys) on seeds ``seed..``; with ``policy``, each frame also holds
    the evaluation episode's chosen candidate and executed grasp pose."""
    from pharmapick.analysis.evaluate import build_config
    from pharmapick.training.eval_workers import run_episode
    from pharmapick.training.factories import make_pick_env

    env = make_pick_env(build_config({"config": config}, []), seed=seed, evaluation=True)
    frames = []
    for i in range(n):
        if policy is None:
            env.set_seed(seed + i)
            td = env.reset()
        else:
            with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
                td = run_episode(policy, env, seed + i)
        f = {k: td.get(k).numpy() for k in FRAME_KEYS}
        f["depth"] = f["depth"][..., 0]
        f["drug"] = int(f["target_drug"][0])
        f["box_drug"] = td.get("box_drug").numpy()
        if policy is not None:
            f["candidate_index"] = int(td.get("candidate_index").reshape(-1)[0])
            f["grasp_pose"] = td.get(("next", "grasp_pose")).numpy().reshape(4)
        frames.append(f)
    env.close()
    return frames


def plan_args(f: dict) -> tuple:
    """The positional arguments of ``plan`` for a rendered frame."""
    return f["rgb"], f["depth"], f["intrinsics"], f["extrinsics"], f["drug"]


def finite(x) -> bool:
    return bool(np.isfinite(np.asarray(x, float)).all())


CODED = ["catalogue=generated", "env=tote", "env.scene.n_boxes=6"]
"""A small tote of coded packs (6 packs of up to 6 SKUs, each pack's GS1 DataMatrix printed on it)."""


def coded_config(config: dict, overrides: list[str] | tuple[str, ...] = CODED) -> dict:
    """A training config with the coded tote's overrides applied (as ``deploy frames`` applies them)."""
    import json
    from dataclasses import asdict

    from pharmapick.analysis.evaluate import build_config

    return json.loads(json.dumps(asdict(build_config({"config": config}, list(overrides))), default=str))


class WindowLog:
    """A window callback that records every window it reads (``view``'s arguments -> the image), so a planner can be
    handed exactly the windows the env's own perception read (the sensor's noise is drawn per window)."""

    def __init__(self, view):
        self.view, self.windows = view, {}

    def __call__(self, u0, v0, width, height, binning=1):
        img = self.view(u0, v0, width, height, binning)
        self.windows[(int(u0), int(v0), int(width), int(height), int(binning))] = img
        return img

    def replay(self) -> "WindowLog":
        """A callback serving the recorded windows (a window never read: KeyError, so the test sees it)."""
        log = WindowLog(None)
        log.windows = dict(self.windows)
        log.view = lambda *a: log.windows[tuple(int(x) for x in a)]
        return log


def render_coded_frames(config: dict, n: int, seed: int, policy) -> list[dict]:
    """``n`` frames of the coded tote on seeds ``seed..``, each with the evaluation episode's choice (the env's own
    perception: the learned detector and the CodeIdentifier over the cell's code camera), the windows that
    perception read (``windows``: a replaying callback), the full sensor tiled after a second reset of the same seed
    (``hires``, ``scale``) and the tote's manifest."""
    from pharmapick.analysis.evaluate import build_config
    from pharmapick.deploy.frames import CameraFrame, coded_frame
    from pharmapick.perception.codes import CodeIdentifier
    from pharmapick.perception.transforms import CandidateRegions
    from pharmapick.training.eval_workers import run_episode
    from pharmapick.training.factories import make_pick_env

    env = make_pick_env(build_config({"config": config}, []), seed=seed, evaluation=True)
    base = env.base_env
    stock = base.task.stock
    regions = next(t for t in env.transform if isinstance(t, CandidateRegions))
    space = base.full_action_spec["action"].space  # the env's action mapping clips poses to its action box
    bounds = (space.low.numpy().reshape(-1, 4)[0], space.high.numpy().reshape(-1, 4)[0])
    frames = []
    for i in range(n):
        log = WindowLog(stock.code_view)  # the env's identifier, built as the env builds it, over a recording view
        regions.identify = CodeIdentifier(log, stock.code_scale, base.catalogue, base.task.pick.today)
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            td = run_episode(policy, env, seed + i)
        f = {k: td.get(k).numpy() for k in FRAME_KEYS}
        f["depth"] = f["depth"][..., 0]
        f["drug"] = int(f["target_drug"][0])
        f["name"] = base.catalogue.names[f["drug"]]
        f["box_drug"] = td.get("box_drug").numpy()
        f["reason"] = int(td.get("perception_reason").reshape(-1)[0])
        f["target_box"] = td.get("target_box").numpy().reshape(5)
        f["candidate_index"] = int(td.get("candidate_index").reshape(-1)[0])
        f["grasp_pose"] = td.get(("next", "grasp_pose")).numpy().reshape(4)
        f["reads"] = [(r.index, r.code) for r in regions.identify.last_reads]
        f["windows"] = log.replay()
        f["bounds"] = bounds
        env.set_seed(seed + i)
        frame, _ = CameraFrame.from_observation(env.reset())
        assert (frame.rgb == f["rgb"]).all()  # the same scene again
        coded_frame(frame, base)
        f["hires"], f["scale"], f["manifest"] = frame.hires, frame.scale, frame.manifest
        frames.append(f)
    env.close()
    return frames


def coded_pack(planner, directory):
    """The shipped pack with the coded tote's config (the same networks): a pack of a coded-stock policy."""
    import json
    import shutil

    from pharmapick.deploy.pack import identity_info, pretrained_dir
    from pharmapick.sim.stock import make_catalogue

    shutil.copytree(pretrained_dir(), directory)
    info = json.loads((directory / "policy.json").read_text())
    info["config"] = coded_config(planner.source.config)
    info["identity"] = identity_info(make_catalogue(info["config"]["catalogue"]), info["config"])
    (directory / "policy.json").write_text(json.dumps(info))
    return directory
