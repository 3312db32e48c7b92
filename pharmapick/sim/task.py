"""``PharmacyPick``: the robosuite suction-pick task (boxed drugs on a table, a suction robot, an overhead camera).

The task composes the cell's parts, each owning its state (:mod:`pharmapick.sim.cell`): the model
(:attr:`PharmacyPick.cell_model`: the MJCF and the compiled model's ids), the random streams
(:attr:`~PharmacyPick.seeds`), the episode's set-up (:attr:`~PharmacyPick.placement`: draws, dressing, poses,
settle), the camera (:attr:`~PharmacyPick.sensing`: pictures, calibration, what shows) and the stock
(:attr:`~PharmacyPick.stock`: lots, serials, printed codes and their readers). One grasp attempt is one episode (the
paper's T = 1): see :meth:`PharmacyPick.execute_grasp`. What a reset sets up (which body is which slot, the drugs,
the requested slot, the resting poses, the criteria and the table) lives in one plain
:class:`~pharmapick.sim.state.PickState` (:attr:`PharmacyPick.pick`), handed down to the parts, the executor's judge
and the interlock.
"""

from __future__ import annotations

import contextlib
import logging
from dataclasses import asdict

import mujoco
import numpy as np
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv

from pharmapick.sim.catalogue import Catalogue
from pharmapick.sim.cell.clearing import burdened, plan_clearing
from pharmapick.sim.cell.config import CellConfig
from pharmapick.sim.cell.model import CellModel
from pharmapick.sim.cell.placement import ScenePlacement
from pharmapick.sim.cell.seeds import EpisodeSeeds
from pharmapick.sim.cell.sensing import Sensing
from pharmapick.sim.cell.stock import Stock
from pharmapick.sim.criteria import GraspCriteria
from pharmapick.sim.executor import GraspExecutor
from pharmapick.sim.faults import FaultDraw, FaultLog, draw_faults
from pharmapick.sim.outcomes import FINAL_REASONS
from pharmapick.sim.randomization import Randomizer
from pharmapick.sim.robots import RobotSpec, make_robot  # registers the gantry with robosuite
from pharmapick.sim.scenes import SceneConfig, make_scene
from pharmapick.sim.state import PickState, TableGeometry
from pharmapick.sim.stock import CatalogueConfig


@contextlib.contextmanager
def _quiet_robosuite():
    log = logging.getLogger("robosuite_logs")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(level)


def _robot_spec(robots) -> RobotSpec:
    """The registry entry for robosuite's ``robots`` argument (one robot: a spec, its name or model name)."""
    return make_robot(robots if isinstance(robots, str | RobotSpec) else list(robots)[0])


class PharmacyPick(ManipulationEnv):
    """Boxed medicines on a pick table under an overhead RGB-D camera, picked by a suction robot."""

    def __init__(
        self,
        robots: str | RobotSpec = "Gantry",
        scene: str | SceneConfig | dict = "multi_drug",
        catalogue: Catalogue | None = None,
        criteria: GraspCriteria | None = None,
        cell: CellConfig | None = None,
        seed: int | None = None,
        today: str = CatalogueConfig.today,
        **kwargs,
    ):
        """``cell``: the camera, segmentation, physics, table, randomization and codes (None: the defaults);
        ``today``: the dispensing date (ISO); ``kwargs``: robosuite's (``control_freq``, ``controller_configs``,
        ``hard_reset``, ...)."""
        self.robot_spec = _robot_spec(robots)
        self._executor: GraspExecutor | None = None
        catalogue = catalogue if catalogue is not None else Catalogue()
        self.scene = make_scene(scene)
        self.scene.validate(catalogue)
        criteria = criteria or GraspCriteria()
        criteria.validate()
        self.cell_config = cfg = cell if cell is not None else CellConfig()
        """The cell's options."""
        cfg.validate()
        table = TableGeometry(np.array(cfg.table_offset, dtype=float), cfg.table_full_size)
        self.pick = PickState(criteria, catalogue, table, slot_drugs=[0] * self.scene.n_boxes, today=str(today))
        """The episode's pick as the last reset set it up (what the parts, the executor's judge and interlock read)."""
        self.codes = catalogue.coded if cfg.codes == "auto" else bool(cfg.codes)
        """Each pack carries its GS1 DataMatrix (GTIN, expiry, batch, serial) on its top and bottom faces."""
        if self.codes and not catalogue.coded:
            raise ValueError("codes=true needs a catalogue whose drugs all have a GTIN and lots (catalogue=generated)")
        randomizer = Randomizer(cfg.randomization) if cfg.randomization.active else None
        self.seeds = EpisodeSeeds(seed)
        """The seed and the episode count every random stream derives from."""
        self.cell_model = CellModel(cfg, self.scene, self.pick, self.codes)
        """The cell's MJCF and, once compiled, its ids and the boxes' geometry now."""
        self.placement = ScenePlacement(self.cell_model, self.pick, self.scene, self.seeds, randomizer)
        """Each episode's randomization draws, dressed slots, poses and settle."""
        self.sensing = Sensing(self.cell_model, self.seeds, self.placement, self._pad_span)
        """The overhead camera: pictures, the told calibration, which packs show."""
        self.stock = Stock(self.cell_model, self.seeds, self.placement, self.sensing)
        """Each slot's lot, serial and printed code, and the cell's code readers."""
        self.faults = FaultLog()
        """This attempt's faults (:mod:`pharmapick.sim.faults`): drawn at each reset from the episode's ``faults``
        stream (nothing under ``faults: none``), what bit and what the cell noticed."""
        kwargs.setdefault("has_renderer", False)
        kwargs.setdefault("has_offscreen_renderer", False)
        kwargs.setdefault("use_camera_obs", False)
        kwargs.setdefault("hard_reset", False)
        kwargs.setdefault("ignore_done", True)
        kwargs.setdefault("horizon", 10_000)
        kwargs.setdefault("initialization_noise", None)
        kwargs.setdefault("gripper_types", "SuctionGripper")
        if kwargs.get("controller_configs") is None and self.robot_spec.controller is not None:
            kwargs["controller_configs"] = self.robot_spec.controller()
        super().__init__(robots=self.robot_spec.model, **kwargs)

    # ----------------------------------------------------------------------------------------- robosuite's hooks
    def _load_model(self):
        super()._load_model()
        spec, robot_model = self.robot_spec, self.robots[0].robot_model
        robot_model.set_base_xpos(spec.base_xpos(robot_model, self.table_z, self.table.full_size[0]))
        compensated = {robot_model.naming_prefix + name for name in spec.gravity_compensated}
        for body in robot_model.worldbody.iter("body"):
            if body.get("name") in compensated:
                body.set("gravcomp", "1")
        for gripper in robot_model.grippers.values():
            if hasattr(gripper, "set_suction_gain"):
                gripper.set_suction_gain(self.criteria.suction_gain)
                gripper.set_bellows(self.criteria.bellows_deg)
        self.model = self.cell_model.build(self.robots)

    def _setup_references(self):
        super()._setup_references()
        if not self.cell_model.bind(self.sim, self.robots):
            return
        if self.cell_config.physics_timestep is not None:
            # robosuite reads its timestep macro once; keep its step loop consistent with the model.
            self.model_timestep = self.cell_config.physics_timestep
        self.placement.bound()

    def _reset_internal(self):
        super()._reset_internal()
        self._place_scene()

    def _place_scene(self) -> None:
        """Set up the next episode: draws, slots dressed and stocked, boxes placed, the robot parked, settled."""
        self.placement.place(lambda: self.executor.park(), self.stock.stock_slots)
        self.placement.serve_what_can_be_served(self.stock.servable())  # a work order asks for what can be served
        self._draw_faults()

    def _draw_faults(self) -> None:
        """This attempt's faults, from (seed, episode) alone; the camera takes its knock, if one is drawn."""
        cfg = self.cell_config.faults
        draw = draw_faults(cfg, self.seeds.episode_generator("faults")) if cfg.active else FaultDraw()
        self.faults = FaultLog(draw)
        self.sensing.new_attempt(self.faults)

    # ----------------------------------------------------------------------------------------- episodes
    def reseed(self, seed: int | None) -> None:
        """Reseed the scene generator and restart the episode count.

        Episode e's scene (drugs, poses, target) is drawn from ``default_rng([seed, e])``: it depends only on
        the seed and the episode index, so setting ``seeds.episode_index`` reproduces any episode (exact resume). A
        seed is a cell with its own stock: the serials it dispensed (:attr:`PickState.dispensed`) start empty (an
        evaluation seed's packs are the same packs each time it is evaluated, not copies of dispensed ones), and a
        work order in progress ends (the next reset sets the seed's first scene up).
        """
        self.seeds.reseed(seed)
        self.sensing.new_cell()
        self.pick.dispensed.clear()
        self.placement.end_order()  # a new seed's first reset sets its scene up

    def reset(self):
        """robosuite reset; its controller loader warns about absent body parts on every reset: silence it."""
        with _quiet_robosuite():
            return super().reset()

    def fast_reset(self) -> None:
        """A new episode without robosuite's robot/controller/observable bookkeeping (~10x cheaper).

        Valid for robots whose spec allows it (both robots today: driven by writing actuator targets, they never run
        robosuite's controllers, which keep internal state); others take the full ``reset``. robosuite's
        observation dict is not refreshed here: read the scene through ``sensing.capture`` and ``box_state``.
        """
        if self.placement.continues():  # the next request of a work order, from the scene as the last one left it
            self.placement.next_request(self.stock.servable())
            self.stock.new_request()
            self._draw_faults()
            return
        if not self.robot_spec.fast_reset or not self.placement.dressed:
            self.reset()
            return
        mujoco.mj_resetData(self.mj_model, self.mj_data)
        self._place_scene()

    def finish_request(self, outcome: dict) -> None:
        """After an attempt of a scene that persists across requests (``scene.order_size`` > 1): the pack it
        dispensed (the requested one, or a wrong one the interlock let through) leaves, the cup lets go, the robot
        parks and the rest settles; the next :meth:`fast_reset` serves the order's next request. Without a call the
        next reset sets up a new scene.

        A pack the scan tunnel could not read (interlock verdict ``no_read``) leaves too, for the cell's exception
        tray (a person reads it), not dispensed: put back, it was picked and not read again and again (34 such packs
        made the 134 no-reads of a 2,000-episode held-out tote evaluation, up to 14 attempts each)."""
        dispensed = bool(outcome.get("success")) or outcome.get("reason") == "wrong_drug"
        unread = outcome.get("interlock") == "no_read"
        slot = int(outcome.get("lifted_slot", -1)) if dispensed or unread else -1
        ex = self.executor
        pose = outcome.get("pose")
        xy = np.asarray(pose[:2], float) if pose is not None and len(pose) == 4 and np.isfinite(pose).all() else None
        final = bool(outcome.get("success")) or outcome.get("reason") in FINAL_REASONS
        self.placement.finish_request(slot, ex.release, ex.park, xy, served=final)
        if self.physics_warnings() > 0:  # the tidy-up blew up: this scene cannot be trusted
            self.recover_physics()

    def scene_snapshot(self) -> np.ndarray:
        """The work order's state between two requests (:meth:`ScenePlacement.snapshot`): a resumed run hands it to
        :meth:`restore_scene` and goes on exactly as this one would."""
        return self.placement.snapshot()

    def restore_scene(self, snapshot) -> None:
        """Go on from a :meth:`scene_snapshot` (of this seed's cell): the next reset serves what this cell's next
        reset served when the snapshot was taken."""

        def set_up() -> None:
            mujoco.mj_resetData(self.mj_model, self.mj_data)
            self._place_scene()

        if not self.placement.dressed:
            self.reset()  # the first set-up of a compiled model is robosuite's own
        self.placement.restore(snapshot, set_up)
        self.stock.new_request()
        self._draw_faults()

    def randomization_summary(self) -> dict[str, float]:
        """This episode's draws in :data:`~pharmapick.sim.randomization.DRAW_FIELDS` (the clean cell's values for
        ``none``), with how far the camera perception was told lies from the true one."""
        out = self.placement.draw_summary()
        out["told_error_mm"], out["told_error_deg"] = self.sensing.told_error
        return out

    # ----------------------------------------------------------------------------------------- simulation
    @property
    def executor(self) -> GraspExecutor:
        """The grasp executor of this task's robot (rebuilt when robosuite rebuilds the sim on a hard reset)."""
        if self._executor is None or self._executor.d is not self.mj_data:
            self._executor = self.robot_spec.make_executor(self)
        return self._executor

    def _pad_span(self) -> float:
        return self.executor.cup.pad_span

    @property
    def mj_model(self) -> mujoco.MjModel:
        """The compiled MuJoCo model."""
        return self.cell_model.m

    @property
    def mj_data(self) -> mujoco.MjData:
        """The live MuJoCo data. robosuite's MjData wrapper offers the raw struct only as ``_data`` (robosuite reads
        it the same way everywhere); this property is the one place pharmapick does."""
        return self.sim.data._data

    def physics_warnings(self) -> int:
        """MuJoCo warnings raised since the episode started (or since :meth:`recover_physics`); > 0 means the
        integration went wrong and the running attempt cannot be trusted."""
        return self.cell_model.warnings_since_mark()

    def recover_physics(self) -> None:
        """Reset MuJoCo's state after a blow-up and restart the warning count (the next reset re-places the scene)."""
        m, d = self.mj_model, self.mj_data
        mujoco.mj_resetData(m, d)
        mujoco.mj_forward(m, d)
        self.cell_model.mark_warnings()
        self.placement.end_order()

    def workspace_bounds(self) -> tuple[list[float], list[float]]:
        """(low, high) of a grasp pose (x, y, z, yaw) over the table; outside is a failed attempt."""
        return self.robot_spec.workspace.bounds(self.table)

    # ----------------------------------------------------------------------------------------- the pick's state
    @property
    def catalogue(self) -> Catalogue:
        """The drugs a slot may hold."""
        return self.pick.catalogue

    @property
    def criteria(self) -> GraspCriteria:
        """When an attempt counts as a success, and what the interlock tolerates."""
        return self.pick.criteria

    @property
    def table(self) -> TableGeometry:
        """The pick table."""
        return self.pick.table

    @property
    def table_z(self) -> float:
        """World z of the table top (m)."""
        return self.pick.table.top_z

    @property
    def box_body(self) -> np.ndarray:
        """MuJoCo body id of each slot's box, [N]."""
        return self.pick.box_body

    @property
    def slot_drugs(self) -> list[int]:
        """Catalogue index of the drug in each slot, [N]."""
        return self.pick.slot_drugs

    @property
    def target_slot(self) -> int:
        """The slot of the requested pack."""
        return self.pick.target_slot

    @property
    def rest_pos(self) -> np.ndarray:
        """World position of each box once the scene settled, [N, 3]."""
        return self.pick.rest_pos

    @property
    def target_drug(self) -> int:
        """Catalogue index of the requested drug."""
        return self.pick.target_drug

    def box_state(self) -> dict:
        """Ground truth per slot: drug index, world pose (x, y, z, qw, qx, qy, qz) and full size (m)."""
        return self.cell_model.box_state()

    # ----------------------------------------------------------------------------------------- acting
    def execute_grasp(self, pose) -> dict:
        """Run one grasp attempt at world pose (x, y, z, yaw); returns the outcome (see GraspOutcome)."""
        return asdict(self.executor.execute(np.asarray(pose, dtype=float)))

    def move_aside(self, chosen: int | None = None) -> dict | None:
        """Where the request has a motion left (``scene.move_aside``) and every pack of the requested drug is covered
        (``chosen`` None), or the pack perception chose (``chosen``, a slot) has a pack on it or leans on one
        (:func:`~pharmapick.sim.cell.clearing.burdened`): the cell moves a pack off (or from under) it to a free
        spot of the tote (:func:`~pharmapick.sim.cell.clearing.plan_clearing`) and returns that motion's outcome;
        None when it may not, need not or nothing can be moved."""
        o = self.placement.order
        if not (self.scene.move_aside and self.executor.can_carry and o.motion + 1 < self.scene.motions_per_request):
            return None
        if chosen is not None and not burdened(self, chosen):
            return None
        plan = plan_clearing(self, self.sensing.grasp_on_face, None if chosen is None else [chosen])
        if plan is None:
            return None
        return asdict(self.executor.relocate(plan.grasp, plan.place))

    def reward(self, action=None):
        """Sparse task reward for robosuite's low-level `step`: 1 while the requested box is held up."""
        d = self.mj_data
        rise = d.xpos[self.box_body[self.target_slot], 2] - self.rest_pos[self.target_slot, 2]
        return float(rise > self.criteria.min_lift)

    def _check_success(self):
        return self.reward() > 0

    def close(self):
        self.sensing.close()
        super().close()
