"""How the transforms are stacked on the simulation: sim -> perception (candidate regions) -> policy -> action map.

``make_perception_env`` returns ``TransformedEnv(PharmacyPickEnv, Compose(CandidateRegions, GraspActionMapping))``:
the policy sees ``observation`` (one candidate crop, [4, S, S]) plus all ``candidates`` for critic-argmax
selection, and acts with the paper's 6-d action in [-1, 1] that the action mapping turns into the world grasp
pose the simulation executes. The detector is looked up by name in
:data:`~pharmapick.perception.config.DETECTORS` (perception's settings and registry live in
:mod:`pharmapick.perception.config`, which needs no simulator).
"""

from __future__ import annotations

import logging

from torchrl.envs import Compose, TransformedEnv

from pharmapick.envs.pick_env import PharmacyPickEnv, make_env
from pharmapick.perception.codes import CodeIdentifier
from pharmapick.perception.config import PerceptionConfig, make_detector
from pharmapick.perception.identity import PackIdentifier
from pharmapick.perception.transforms import GraspActionMapping
from pharmapick.seeding import stack_seeds

DEPTH_DETECTOR_LAYOUTS = ("scatter",)
"""The scene layouts the depth detector is for: it segments packs by their height above the table and colour, so
touching packs (``clutter``) merge (success 0.02 there, 165 of 200 perception_failed)."""
_LOG = logging.getLogger("pharmapick.perception")


def make_perception_env(
    scene="multi_drug",
    robot: str = "gantry",
    seed: int | None = None,
    perception: PerceptionConfig | None = None,
    base_env: PharmacyPickEnv | None = None,
    with_candidates: bool = True,
    with_image: bool = False,
    **env_overrides,
) -> TransformedEnv:
    """The simulation with the candidate-region and action-mapping transforms stacked on it.

    ``with_candidates`` keeps every candidate crop in the observation (needed to score them all, i.e. for
    critic-argmax selection at evaluation); ``with_image`` adds the whole-image observation [4, H, W] for
    methods that do not use candidates.
    """
    cfg = perception or PerceptionConfig()
    base = base_env if base_env is not None else make_env(scene, robot, seed=seed, **env_overrides)
    det_seed, sel_seed = stack_seeds(seed)
    layout = base.task.scene.layout
    detector = make_detector(cfg.detector, base.catalogue, seed=det_seed, layout=layout)
    if cfg.detector.name == "depth" and layout not in DEPTH_DETECTOR_LAYOUTS:
        _LOG.warning(
            "detector=depth is for separated packs (scene layouts: %s); on %r it finds ~2%% of touching packs "
            "(docs/detector.md): use detector=learned",
            ", ".join(DEPTH_DETECTOR_LAYOUTS),
            layout,
        )
    packs = base.task.scene.n_boxes
    regions = cfg.candidate_regions(
        detector, seed=sel_seed, with_candidates=with_candidates, with_image=with_image, packs=packs
    )
    identify = None
    if base.task.codes:  # identity from each pack's printed code, read from windows of the full sensor
        stock, pick = base.task.stock, base.task.pick
        codes = CodeIdentifier(
            stock.code_view, stock.code_scale, base.catalogue, pick.today, scene_token=lambda: stock.prints
        )
        # where no code of the SKU reads: its appearance against the tote's manifest (the SKUs put into it)
        manifest = (lambda: sorted(set(pick.slot_drugs))) if cfg.identify_by_appearance else None
        identify = PackIdentifier(codes, manifest)
    regions.identify = identify
    mapping = GraspActionMapping(cfg.action_mapping())
    return TransformedEnv(base, Compose(regions, mapping))
