"""robosuite models for pharmapick: the suction gripper and printed medicine boxes (the gantry: sim/robots/gantry.py).

Suction is a MuJoCo ``adhesion`` actuator on the cup body rather than a run-time weld: adhesion is force
limited (``gain`` newtons, like a vacuum cup's holding force), so a too-heavy box, a grasp over the rim or a
grasp on a box edge fails physically, and the force sensor reads what a real vacuum-pressure/force check would.
A weld always holds whatever it touches, which would make the success check meaningless.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import numpy as np
from robosuite.models.grippers import register_gripper
from robosuite.models.grippers.gripper_model import GripperModel
from robosuite.models.objects import BoxObject
from robosuite.utils.mjcf_utils import CustomMaterial, array_to_string

from pharmapick.sim.catalogue import DrugSpec

ASSETS = os.path.join(os.path.dirname(__file__), "assets")

BELLOWS_STIFFNESS = 0.05
"""The bellows' spring back to the cup's axis (N m / rad)."""
BELLOWS_DAMPING = 0.002
"""... and its damping (N m s / rad)."""

# Distance from the gripper mount (the robot's hand frame) to the contact face of the suction pads, metres.
SUCTION_TIP_OFFSET = 0.062 + 0.002


@register_gripper
class SuctionGripper(GripperModel):
    """Vacuum suction cup: one degree of freedom (suction on/off), five pads, a touch sensor at the cup."""

    def __init__(self, idn=0):
        super().__init__(os.path.join(ASSETS, "suction_gripper.xml"), idn=idn)

    def set_suction_gain(self, gain_n: float) -> None:
        """Set the holding force of the cup (newtons at full suction)."""
        act = self.actuator.find("./adhesion")
        act.set("gain", f"{float(gain_n):.6g}")

    def set_bellows(self, range_deg: float, stiffness: float = BELLOWS_STIFFNESS, damping: float = BELLOWS_DAMPING):
        """Let the cup head tilt up to ``range_deg`` about two horizontal axes through the pads' plane, sprung back to
        the cup's axis (a bellows cup's angle compensation); 0 keeps it rigid."""
        if range_deg <= 0:
            return
        cup = self.worldbody.find(f".//body[@name='{self.naming_prefix}cup']")
        limit = np.radians(range_deg)
        for k, axis in enumerate(("1 0 0", "0 1 0")):
            joint = ET.Element(
                "joint",
                name=f"{self.naming_prefix}bellows_{'xy'[k]}",
                type="hinge",
                pos="0 0 -0.001",
                axis=axis,
                limited="true",
                range=f"{-limit:.6g} {limit:.6g}",
                stiffness=f"{stiffness:.6g}",
                damping=f"{damping:.6g}",
                armature="1e-6",
            )
            cup.insert(k, joint)

    def format_action(self, action):
        """Identity: robosuite's GRIP controller already rescales into the actuator's ctrlrange [0, 1]."""
        return action

    @property
    def speed(self):
        return 1.0

    @property
    def dof(self):
        return 1

    @property
    def init_qpos(self):
        return np.zeros(0)

    @property
    def _important_geoms(self):
        pads = ["pad_c", "pad_px", "pad_nx", "pad_py", "pad_ny"]
        return {
            "left_finger": [],
            "right_finger": [],
            "left_fingerpad": [],
            "right_fingerpad": [],
            "pads": pads,
        }

    @property
    def _important_sensors(self):
        return {"force_ee": "force_ee", "torque_ee": "torque_ee", "touch": "suction_touch"}


CODE_TEXTURE_PX = (120, 120)
"""Width and height of each box's code texture (texels; MuJoCo maps a 2-d texture whole onto each face of the code
patch). The pack's GS1 DataMatrix with a 4-module quiet zone is drawn to fill it, on a patch of the symbol's shape:
a square symbol (22 x 22 modules, 30 with the quiet zone: every generated pack's) at 4 texels per module. A
rectangular symbol (zxing-cpp chooses one for some short contents, e.g. an 8 x 64) is stretched and reads poorly
(GS1 Healthcare recommends the square format)."""
CODE_MODULE_M = 0.00055
"""Printed size of one DataMatrix module (m): a 24 x 24 symbol with its quiet zone is 13 mm square (smaller where a
pack's face is smaller), an 18 x 38 one 10 x 21 mm."""


class DrugBox(BoxObject):
    """A medicine box: a free box with the drug's mass, plus a printed label panel and stripe on its top face, and
    with ``codes`` its GS1 DataMatrix printed on the top and the bottom face (one texture per box, written at each
    reset: :meth:`pharmapick.sim.cell.stock.Stock.print_codes`)."""

    def __init__(self, name: str, drug: DrugSpec, friction=(1.0, 0.005, 0.0001), codes: bool = False):
        self.drug = drug
        self.codes = codes
        half = np.asarray(drug.size_m, dtype=float) / 2.0
        volume = float(np.prod(2 * half))
        super().__init__(
            name=name,
            size=half.tolist(),
            rgba=[*drug.color, 1.0],
            density=drug.mass_kg / volume,
            friction=list(friction),
            solref=[0.004, 1.0],
            obj_type="all",
            duplicate_collision_geoms=True,
        )
        if codes:
            w, h = (str(v) for v in CODE_TEXTURE_PX)
            self.append_material(
                CustomMaterial(
                    texture=None,  # a blank built-in texture, written at each reset (no file)
                    tex_name="code",
                    mat_name="code",
                    tex_attrib={"type": "2d", "builtin": "flat", "rgb1": "1 1 1", "width": w, "height": h},
                    mat_attrib={"texrepeat": "1 1", "specular": "0.05", "shininess": "0.1"},
                )
            )

    def _get_object_subtree(self):
        obj = super()._get_object_subtree()
        hx, hy, hz = np.asarray(self.drug.size_m) / 2.0
        # Label panel: inner 80% x 70% of the top face, 0.5 mm proud; a dark stripe along its long side.
        label = {
            "name": "label_visual",
            "type": "box",
            "pos": array_to_string([0.0, 0.0, hz]),
            "size": array_to_string([0.80 * hx, 0.70 * hy, 0.00025]),
            "rgba": array_to_string([*self.drug.label_color, 1.0]),
            "group": "1",
            "contype": "0",
            "conaffinity": "0",
            "mass": "1e-8",
        }
        stripe = dict(label)
        stripe.update(
            name="stripe_visual",
            pos=array_to_string([0.0, 0.84 * hy, hz]),
            size=array_to_string([0.85 * hx, 0.07 * hy, 0.0003]),
            rgba=array_to_string([*self.drug.stripe_color, 1.0]),
        )
        obj.append(ET.Element("geom", attrib=label))
        obj.append(ET.Element("geom", attrib=stripe))
        if self.codes:  # placed and sized per pack at reset; the bottom one turned over so it reads from below
            for name, quat in (("code_top", "1 0 0 0"), ("code_bottom", "0 1 0 0")):
                code = dict(label, name=name, material="code", rgba="1 1 1 1", quat=quat)
                code["size"] = array_to_string([24 * CODE_MODULE_M / 2, 24 * CODE_MODULE_M / 2, 0.0004])
                obj.append(ET.Element("geom", attrib=code))
        return obj
