"""Setting up an episode's pick: the randomization draws, the slots dressed as the sampled drugs, the boxes placed
and settled.

The model is compiled once (``hard_reset=False``, ~2 ms resets instead of ~200 ms): each reset re-dresses the fixed
box slots as the sampled drugs by writing their size, mass, inertia and colours into the compiled model, places
them, parks the robot out of the camera's view and lets the stack settle (:meth:`ScenePlacement.place`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from pharmapick.sim.catalogue import DrugSpec
from pharmapick.sim.cell.model import CellModel
from pharmapick.sim.cell.seeds import EpisodeSeeds
from pharmapick.sim.randomization import CellDraw, LabelArt, PickDraw, Randomizer, label_art, neutral_summary
from pharmapick.sim.scenes import (
    STACKED_LAYOUTS,
    SceneConfig,
    next_request,
    retry_slot,
    sample_placement,
    uncovered_target,
)
from pharmapick.sim.state import PickState

TIDY_RELEASE_STEPS = 30
"""After a request of a scene that persists: physics steps with the suction off before the robot parks (a held pack
drops back: 0.12 s at the 4 ms step, as long as a pack takes to fall 7 cm)."""
TIDY_SETTLE_STEPS = 100
"""After a request of a scene that persists: the settle's most physics steps (it stops once every box is at rest)."""
ORDER_KEEPS = (
    "size_delta",
    "mass_scale",
    "friction_scale",
    "label_variant",
    "light_scale",
    "ambient_scale",
    "color_temp_k",
    "exposure",
    "white_balance",
)
"""What the requests of a work order share of their randomization draws (:class:`PickDraw` fields): each pack stays
itself (size, mass, friction, label art) and the tote is seen in one lighting session (lamps, colour temperature,
exposure, white balance: a real cell's pictures seconds apart do not change light); per picture only the camera's
vibration, the sensor's noise and the cup's seal are drawn again."""
_KEPT_SUMMARY = ("light_scale", "ambient_scale", "color_temp_k", "exposure", "white_balance_red", "white_balance_blue")
SNAPSHOT_HEAD = 7
"""A scene snapshot's leading values: the order's first episode, its requests, whether it continues, the next
episode, the current request's motions, whether it is tried again and its slot (:meth:`ScenePlacement.snapshot`)."""
SETTLE_CHECK_STEPS = 10
"""The settle checks whether the boxes are at rest every this many physics steps."""
REST_RIM_M = 0.05
"""A box's angular speed counts as this rim's speed at rest checks (m: about a pack's half diagonal)."""


@dataclass
class WorkOrder:
    """Where a scene that persists across requests stands (:attr:`SceneConfig.order_size`)."""

    start_episode: int = -1
    """The episode that set the scene up (its draws: the packs, their poses, lots and dressing)."""
    requests: int = 0
    """Requests set up from it so far (the current one included)."""
    finished: bool = False
    """The current request was tidied up after (:meth:`ScenePlacement.finish_request`): the next may follow."""
    motion: int = 0
    """The current attempt's index among its request's (0: the request's first)."""
    retry: bool = False
    """The next reset tries the current request again (:attr:`SceneConfig.motions_per_request`)."""

    @property
    def request(self) -> int:
        """The current request's index in the order (0: the scene was set up for it)."""
        return self.requests - 1


class ScenePlacement:
    """Each episode's draws, dressing, poses and settle, written into the cell's compiled model."""

    def __init__(
        self, model: CellModel, pick: PickState, scene: SceneConfig, seeds: EpisodeSeeds, randomizer: Randomizer | None
    ) -> None:
        self.model, self.pick, self.scene, self.seeds = model, pick, scene, seeds
        self.randomizer = randomizer
        """None for the clean cell: nothing is drawn or written and the task is exactly the unrandomized one."""
        self.cell: CellDraw | None = None
        """This seed's cell draws (camera mounting, light fixtures, table); None for the clean cell."""
        self.pick_draw: PickDraw | None = None
        """This episode's draws (lights, camera, sensors, packs); None for the clean cell."""
        self.dressed = False
        """Whether the slots were dressed since the model was compiled."""
        self.settle_steps = 0
        """The physics steps the last settle ran."""
        self.settles = 0
        """How many settles ran: a picture taken before the last one shows another scene."""
        self._cell_seed: int | None = None
        self._base_friction: np.ndarray | None = None
        self.order = WorkOrder()
        """The requests served from the scene set up last (:attr:`SceneConfig.order_size`)."""

    def bound(self) -> None:
        """A newly compiled model: remember its nominal values and write the cell into it again; its slots are not
        dressed yet."""
        self.dressed = False
        if self.randomizer is not None:
            m = self.model.m
            suction = [i for i in range(m.nu) if m.actuator(i).name.endswith("suction")]
            cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "overhead")
            self.randomizer.remember(m, cam, self.model.geom_id("table_visual"), suction[0])
            self._cell_seed = None

    def dress_slot(
        self, slot: int, drug: DrugSpec, size_m=None, mass_kg: float | None = None, art: LabelArt | None = None
    ) -> None:
        """Write `drug`'s size, mass, inertia and colours into box slot `slot` of the compiled model (``size_m``,
        ``mass_kg``, ``art``: this pack's own where it differs from its SKU's, see sim/randomization.py)."""
        m = self.model.m
        art = art or LabelArt()
        hx, hy, hz = (np.asarray(drug.size_m if size_m is None else size_m) / 2.0).tolist()
        g = self.model.box_geoms[slot]
        for k in ("col", "vis"):
            m.geom_size[g[k]] = (hx, hy, hz)
            m.geom_rbound[g[k]] = float(np.sqrt(hx * hx + hy * hy + hz * hz))
            m.geom_aabb[g[k]] = (0.0, 0.0, 0.0, hx, hy, hz)
        m.geom_rgba[g["vis"]] = (*(art.box_rgb or drug.color), 1.0)
        (fx, fy), (ox, oy) = art.label_frac, art.label_offset
        m.geom_pos[g["label"]] = (ox * hx, oy * hy, hz)
        m.geom_size[g["label"]] = (fx * hx, fy * hy, 0.00025)
        m.geom_rgba[g["label"]] = (*(art.label_rgb or drug.label_color), 1.0)
        sx, sy = art.stripe_frac
        m.geom_pos[g["stripe"]] = (0.0, art.stripe_y * hy, hz)
        m.geom_size[g["stripe"]] = (sx * hx, sy * hy, 0.0003)
        m.geom_rgba[g["stripe"]] = (*(art.stripe_rgb or drug.stripe_color), 1.0)
        b = self.pick.box_body[slot]
        mass = drug.mass_kg if mass_kg is None else float(mass_kg)
        lx, ly, lz = 2 * hx, 2 * hy, 2 * hz
        m.body_mass[b] = mass
        m.body_inertia[b] = (
            mass / 12 * (ly**2 + lz**2),
            mass / 12 * (lx**2 + lz**2),
            mass / 12 * (lx**2 + ly**2),
        )

    def place(self, park: Callable[[], None], dressed: Callable[[], None]) -> None:
        """Sample the episode's drugs and poses, dress the slots, park the robot (``park``) and let the boxes settle;
        ``dressed`` runs once the slots hold this episode's drugs (the stock's codes are printed then)."""
        m, d, pick, catalogue = self.model.m, self.model.d, self.pick, self.pick.catalogue
        rng = self.seeds.next_scene()
        self.order = WorkOrder(start_episode=self.seeds.current_episode, requests=1)
        self.model.return_slots()
        draw = self._draw_randomization()
        size_delta = None if draw is None else draw.size_delta
        placement = sample_placement(self.scene, catalogue, rng, pick.table.top_z, size_delta=size_delta)
        sizes = np.array([catalogue[k].size_m for k in placement.drugs])
        if draw is not None:
            sizes = sizes + draw.size_delta
            self._dress_randomized(placement.drugs, sizes, draw)
            mujoco.mj_setConst(m, d)
            self.dressed = True
        elif placement.drugs != pick.slot_drugs or not self.dressed:
            for i, drug in enumerate(placement.drugs):
                self.dress_slot(i, catalogue[drug])
            mujoco.mj_setConst(m, d)
            self.dressed = True
        pick.slot_drugs = list(placement.drugs)
        pick.slot_size = sizes
        dressed()
        pick.target_slot = placement.target_slot
        qpos, qvel = self.model.box_qpos, self.model.box_qvel
        for i in range(self.scene.n_boxes):
            a = qpos[i]
            yaw = placement.yaws[i]
            d.qpos[a : a + 3] = placement.positions[i] + pick.table.offset * np.array([1.0, 1.0, 0.0])
            d.qpos[a + 3 : a + 7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
            d.qvel[qvel[i] : qvel[i] + 6] = 0.0
        park()
        self.settle(150 if self.scene.layout in STACKED_LAYOUTS else 10)
        if self.scene.layout in STACKED_LAYOUTS and self.scene.target == "random":
            # A request for a pack that a neighbour slid onto while settling goes to one nothing lies on.
            yaws = self.model.box_yaws()
            pick.target_slot = uncovered_target(pick.target_slot, pick.rest_pos, pick.slot_size, yaws, rng)

    # ----------------------------------------------------------------------------------------- work orders
    def continues(self) -> bool:
        """Whether the next reset serves the next request of the current order from the scene as it is: the order
        has requests left, its last request was tidied up after and a pack is left."""
        o, size = self.order, self.scene.order_size
        more = o.requests < size or o.retry
        return self.persists and o.finished and more and bool(self.pick.present.any())

    @property
    def persists(self) -> bool:
        """Whether the scene outlives an attempt: several requests per set-up, or several attempts per request."""
        return self.scene.order_size > 1 or self.scene.motions_per_request > 1

    def serve_what_can_be_served(self, servable: np.ndarray) -> None:
        """A work order asks the tote for what it can serve (as a warehouse system that knows each lot's expiry
        does): an order's first request for a pack that may not be dispensed (``servable`` [N] bool: not expired) goes
        to one that may, nothing lying on it, where there is one (drawn from the episode's ``request`` stream)."""
        pick = self.pick
        if not self.persists or self.scene.target != "random" or servable[pick.target_slot] or not servable.any():
            return
        rng = self.seeds.episode_generator("request")
        yaws = self.model.box_yaws()
        pick.target_slot = next_request(self.scene, pick.present, pick.rest_pos, pick.slot_size, yaws, rng, servable)

    def next_request(self, servable: np.ndarray | None = None) -> None:
        """Set up the next request of the order on the scene as the last one left it (settled by
        :meth:`finish_request`): this episode's picture draws (camera vibration, sensor noise, seal; the order keeps
        :data:`ORDER_KEEPS`) and the requested pack, one still there (:func:`~pharmapick.sim.scenes.next_request`;
        one of ``servable`` [N] bool, the packs that may be dispensed, where there is one)."""
        rng = self.seeds.next_scene()
        self._draw_randomization(keep=self.pick_draw)
        pick, o = self.pick, self.order
        yaws = self.model.box_yaws()
        if o.retry:  # the request again, on the scene its last attempt left
            pick.target_slot = retry_slot(
                self.scene, pick.target_slot, pick.slot_drugs, pick.present, pick.rest_pos, pick.slot_size, yaws
            )
            o.motion += 1
        else:
            pick.target_slot = next_request(
                self.scene, pick.present, pick.rest_pos, pick.slot_size, yaws, rng, servable
            )
            o.requests += 1
            o.motion = 0
        o.retry = o.finished = False
        mujoco.mj_forward(self.model.m, self.model.d)  # the camera as this request's draws mounted it
        self.settles += 1  # the next picture shows this request's scene

    def finish_request(
        self,
        dispensed_slot: int,
        release: Callable[[int], None],
        park: Callable[[], None],
        xy=None,
        served: bool = True,
    ) -> None:
        """After an attempt on a scene that persists: the dispensed pack (``dispensed_slot``, -1: none) leaves, the
        cup lets go of anything it holds (``release(steps)``; with a contact radius only the packs near ``xy``, where
        it grasped, take part), the robot parks (``park``) and the rest settles where it fell; a request not
        ``served`` (nor ended: :data:`~pharmapick.sim.outcomes.FINAL_REASONS`) is tried again while it has attempts
        left. A scene set up per episode is left as the attempt left it."""
        if not self.persists:
            return
        o = self.order
        o.retry = not served and o.motion + 1 < self.scene.motions_per_request
        if dispensed_slot >= 0:
            self.model.remove_slot(dispensed_slot)
        radius = self.scene.contact_radius
        held = self.model.hold_far(xy, radius) if radius > 0 and xy is not None else []
        release(TIDY_RELEASE_STEPS)
        park()
        if held:  # what fell comes to rest among the packs near it, then every pack settles together
            self.settle(TIDY_SETTLE_STEPS)
            self.model.release_held(held)
        self.settle(TIDY_SETTLE_STEPS)
        d = self.model.d
        d.qacc_warmstart[:] = 0.0  # what a restored scene starts from too (:meth:`restore`)
        d.time = 0.0
        self.order.finished = self.pick.present.any()

    def snapshot(self) -> np.ndarray:
        """The order's state between two requests, as one float64 vector: what :meth:`restore` needs to go on exactly
        as this scene would (the order's first episode, its requests, the next episode, which packs are left and the
        physics' positions, controls and activations; the velocities are 0 after :meth:`finish_request`'s settle).
        All zeros but the next episode when no order continues."""
        m, d, o, n = self.model.m, self.model.d, self.order, self.scene.n_boxes
        out = np.zeros(SNAPSHOT_HEAD + n + m.nq + m.nu + m.na)
        out[3] = self.seeds.episode_index
        if self.continues():
            out[:3] = (o.start_episode, o.requests, 1.0)
            out[4:7] = (o.motion, float(o.retry), self.pick.target_slot)
            out[SNAPSHOT_HEAD : SNAPSHOT_HEAD + n] = self.pick.present
            out[SNAPSHOT_HEAD + n :] = np.concatenate([d.qpos, d.ctrl, d.act])
        return out

    def restore(self, snapshot: np.ndarray, set_up: Callable[[], None]) -> None:
        """Go on from a :meth:`snapshot`: ``set_up()`` sets up the order's first episode (its packs, lots and
        dressing, drawn again from the seed), then the positions, the packs left and the counts are the snapshot's;
        the next reset serves the order's next request. A snapshot of no order only sets the next episode."""
        snap = np.asarray(snapshot, dtype=np.float64)
        m, d, n = self.model.m, self.model.d, self.scene.n_boxes
        if len(snap) != SNAPSHOT_HEAD + n + m.nq + m.nu + m.na:
            raise ValueError(f"a scene snapshot of {len(snap)} values does not fit this cell's model")
        next_episode = int(snap[3])
        if snap[2] > 0:
            self.seeds.episode_index = int(snap[0])
            set_up()
            present = snap[SNAPSHOT_HEAD : SNAPSHOT_HEAD + n] > 0.5
            for slot in np.flatnonzero(~present):
                self.model.remove_slot(int(slot))
            state = snap[SNAPSHOT_HEAD + n :]
            d.qpos[:], d.ctrl[:], d.act[:] = state[: m.nq], state[m.nq : m.nq + m.nu], state[m.nq + m.nu :]
            d.qvel[:] = 0.0
            d.qacc_warmstart[:] = 0.0
            d.time = 0.0
            mujoco.mj_forward(m, d)
            self.pick.rest_pos = d.xpos[self.pick.box_body].copy()
            self.pick.rest_up = d.xmat[self.pick.box_body].reshape(-1, 3, 3)[:, :, 2].copy()
            self.model.mark_warnings()
            self.order = WorkOrder(
                start_episode=int(snap[0]), requests=int(snap[1]), finished=True, motion=int(snap[4]), retry=snap[5] > 0
            )
            self.pick.target_slot = int(snap[6])
        self.seeds.episode_index = next_episode

    def end_order(self) -> None:
        """The scene cannot serve another request (e.g. its physics was reset): the next reset sets up a new one."""
        self.order.finished = False

    def draw_cell(self) -> None:
        """Write this seed's cell (and its current episode's draws) into the model without placing a scene: what a
        calibration of the cell alone needs (``python -m pharmapick.bench calibration``)."""
        self._draw_randomization()

    def _draw_randomization(self, keep: PickDraw | None = None) -> PickDraw | None:
        """This episode's draws (the cell's first when the seed changed), written into the model; None: clean cell.
        ``keep``: the work order's draws so far, whose :data:`ORDER_KEEPS` this episode keeps."""
        rz = self.randomizer
        if rz is None:
            self.pick_draw = None
            return None
        m, seeds = self.model.m, self.seeds
        if self._cell_seed != seeds.base_seed:
            self.cell = rz.draw_cell(seeds.cell_generator(), self.pick.table.top_z)
            rz.apply_cell(m, self.cell, self.model.n_main_lights)
            self._cell_seed = seeds.base_seed
        draw = rz.draw_pick(seeds.episode_generator("randomization"), self.scene.n_boxes, self.cell)
        if keep is not None:
            summary = {**draw.summary, **{k: keep.summary[k] for k in _KEPT_SUMMARY if k in keep.summary}}
            draw = replace(draw, **{k: getattr(keep, k) for k in ORDER_KEEPS}, summary=summary)
        rz.apply_pick(m, self.cell, draw, self.model.n_main_lights)
        self.pick.mass_spread = rz.cfg.pack_mass
        self.pick_draw = draw
        return draw

    def _dress_randomized(self, drugs: list[int], sizes: np.ndarray, draw: PickDraw) -> None:
        m = self.model.m
        for i, k in enumerate(drugs):
            drug = self.pick.catalogue[k]
            art = label_art(
                drug.name,
                *(tuple(c) for c in (drug.color, drug.label_color, drug.stripe_color)),
                int(draw.label_variant[i]),
            )
            self.dress_slot(i, drug, size_m=sizes[i], mass_kg=drug.mass_kg * draw.mass_scale[i], art=art)
            g = self.model.box_geoms[i]["col"]
            if self._base_friction is None:
                self._base_friction = m.geom_friction[g].copy()
            m.geom_friction[g] = self._base_friction * np.array([draw.friction_scale[i], 1.0, 1.0])

    def settle(self, steps: int) -> None:
        """Let the boxes come to rest, for at most `steps` physics steps (checked every 10: see
        :attr:`SceneConfig.rest_speed`), and take their poses as the episode's resting ones (what
        :func:`~pharmapick.sim.outcomes.judge` measures rise and tilt against)."""
        m, d, pick = self.model.m, self.model.d, self.pick
        mujoco.mj_forward(m, d)
        tol, done = self.scene.rest_speed, 0
        while done < steps:
            n = min(SETTLE_CHECK_STEPS, steps - done)
            mujoco.mj_step(m, d, nstep=n)
            done += n
            if tol > 0 and self._boxes_at_rest(tol):
                break
        self.settle_steps = done
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        pick.rest_pos = d.xpos[pick.box_body].copy()
        pick.rest_up = d.xmat[pick.box_body].reshape(-1, 3, 3)[:, :, 2].copy()
        self.model.mark_warnings()
        self.settles += 1

    def _boxes_at_rest(self, speed: float) -> bool:
        """Every box slower than `speed` (m/s), and its rim (angular speed x :data:`REST_RIM_M`) too."""
        v = self.model.d.qvel[self.model.box_dofs].reshape(-1, 6)
        return bool(np.abs(v[:, :3]).max() < speed and np.abs(v[:, 3:]).max() * REST_RIM_M < speed)

    def suction_gain(self) -> float:
        """The cup's holding force at full suction this pick (N): the criteria's, times this pick's seal quality."""
        gain = self.pick.criteria.suction_gain
        return gain * self.pick_draw.seal if self.pick_draw is not None else gain

    def draw_summary(self) -> dict[str, float]:
        """This episode's draws in :data:`~pharmapick.sim.randomization.DRAW_FIELDS` (the clean cell's values for
        ``none``), less what perception was told of the camera (the sensing's)."""
        out = dict(self.pick_draw.summary) if self.pick_draw is not None else neutral_summary()
        if self.pick_draw is not None:
            out["target_label_variant"] = float(self.pick_draw.label_variant[self.pick.target_slot])
        return out
