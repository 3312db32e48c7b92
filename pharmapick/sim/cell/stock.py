"""The cell's stock: which lot and serial each slot's pack is, the GS1 DataMatrix printed on it, and the two cameras
that read such codes (windows of the overhead camera's full sensor, and the interlock's scanner under the cup).
"""

from __future__ import annotations

import cv2
import mujoco
import numpy as np

from pharmapick.gs1 import PackCode, datamatrix, read_codes
from pharmapick.sim.cell.model import CellModel
from pharmapick.sim.cell.placement import ScenePlacement
from pharmapick.sim.cell.seeds import EpisodeSeeds
from pharmapick.sim.cell.sensing import CODE_WINDOW_MAX, Sensing
from pharmapick.sim.models import CODE_MODULE_M, CODE_TEXTURE_PX

CODE_PITCH_M = 0.00021
"""With printed codes, the overhead camera's full sensor resolves at least this on the table (m per pixel): its side
is :attr:`Stock.code_scale` times the picture's (8: 2048 x 2048 for the 256 x 256 picture of the default cell; 12
for the tote's wider view). Perception detects on the picture and reads codes from windows of the full sensor
(:meth:`Stock.code_view`), as industrial cameras read out a region of interest."""
SCANNER_PITCH_M = 0.00022
"""The interlock scanner's pixel pitch on the held pack's bottom face (m): ~2.5 pixels per code module."""
SCANNER_PX_MAX = 896
"""The largest side of the scanner's picture (pixels)."""
SCANNER_GAP_M = 0.09
"""How far from the held pack's bottom face each of the interlock's scanner cameras looks from (m)."""
SCANNER_TILTS_DEG = (0.0, 30.0, 60.0, 90.0)
"""The scan tunnel's cameras: one looking straight up, and rings of eight (every 45 degrees around) tilted this far
from the vertical, up to side cameras looking across: a held pack whose bottom face leans still faces one of them
within ~20 degrees."""
_SERIAL_DIGITS = np.array(list("0123456789"))
"""Serials are 12 random digits (as many manufacturers issue them): with them every generated pack's code is a 22 x 22
symbol, the square format GS1 Healthcare recommends."""


class Stock:
    """Each slot's pack as stock (lot, serial) and its printed code, and reading codes in the cell."""

    def __init__(self, model: CellModel, seeds: EpisodeSeeds, placement: ScenePlacement, sensing: Sensing) -> None:
        """``model`` holds the cell's config and pick state."""
        self.model, self.seeds, self.placement, self.sensing = model, seeds, placement, sensing
        self.cfg, self.pick = model.cfg, model.pick
        self.codes = model.codes
        """Each pack carries its GS1 DataMatrix on its top and bottom faces."""
        self._code_reads = 0
        self.prints = 0
        """How many times codes were printed (a new scene's stock: a new tote for the reader's kept view)."""
        self.last_scan_cameras = 0
        """The scanner cameras the last :meth:`scan_held` read before a code decoded (or all it tried)."""

    def draw(self) -> None:
        """Each slot's stock lot (one of its drug's lots, uniformly) and serial, from the episode's stock stream."""
        rng = self.seeds.episode_generator("stock")
        catalogue, pick = self.pick.catalogue, self.pick
        lots = [int(rng.integers(len(catalogue[k].lots))) for k in pick.slot_drugs]
        serials = ["".join(rng.choice(_SERIAL_DIGITS, 12)) for _ in pick.slot_drugs]
        pick.slot_lots, pick.slot_serials = lots, serials
        self._code_reads = 0

    def servable(self) -> np.ndarray:
        """Which slots' packs may be dispensed today, [N] bool: not expired (every pack without printed codes)."""
        n = len(self.pick.slot_drugs)
        if not self.codes:
            return np.ones(n, bool)
        return np.array([not self.pack_code(s).expired(self.pick.today) for s in range(n)], bool)

    def new_request(self) -> None:
        """A new request of a work order on the same stock: the code sensor's noise draws start again (from the
        request's episode)."""
        self._code_reads = 0

    def stock_slots(self) -> None:
        """With codes: draw the episode's stock and print its codes (the placement's step once slots are dressed)."""
        if self.codes:
            self.draw()
            self.print_codes()

    def pack_code(self, slot: int) -> PackCode | None:
        """What slot ``slot``'s printed code says (ground truth: what was printed), or None without codes."""
        if not self.codes:
            return None
        drug = self.pick.catalogue[self.pick.slot_drugs[slot]]
        lot = drug.lots[self.pick.slot_lots[slot]]
        return PackCode(drug.gtin.zfill(14), lot.expiry, lot.batch, self.pick.slot_serials[slot])

    def print_codes(self) -> None:
        """Print each slot's GS1 DataMatrix: the symbol, with a 4-module quiet zone, drawn to fill the slot's
        code texture, and the code patches on its top and bottom faces shaped like the symbol (square, or oblong for
        a rectangular one; :data:`CODE_MODULE_M` per module, smaller where the face is small), near the face's +x
        end. The textures go to the cameras made so far."""
        m, (w, h) = self.model.m, CODE_TEXTURE_PX
        self.prints += 1
        for slot, tex in enumerate(self.model.code_textures):
            symbol = np.pad(datamatrix(self.pack_code(slot)), 3, constant_values=255)  # quiet zone: 4 modules
            image = cv2.resize(symbol, (w, h), interpolation=cv2.INTER_NEAREST)  # it maps whole onto the patch
            adr, n = m.tex_adr[tex], m.tex_nchannel[tex]
            m.tex_data[adr : adr + w * h * n] = np.repeat(image[::-1].reshape(-1), n)
            hx, hy, hz = self.pick.slot_size[slot] / 2
            half_x, half_y = symbol.shape[1] * CODE_MODULE_M / 2, symbol.shape[0] * CODE_MODULE_M / 2
            fit = min(1.0, 0.9 * hx / half_x, 0.84 * hy / half_y)
            half_x, half_y = half_x * fit, half_y * fit
            x = max(0.0, hx - half_x - min(0.004, 0.1 * hx))
            g = self.model.box_geoms[slot]
            for key, z in (("code_top", hz), ("code_bottom", -hz)):
                m.geom_pos[g[key]] = (x, 0.0, z)
                m.geom_size[g[key]] = (half_x, half_y, 0.0004)
                m.geom_rbound[g[key]] = float(np.hypot(half_x, half_y))
            if self.sensing.camera is not None:
                self.sensing.camera.upload_texture(tex)

    @property
    def code_scale(self) -> int:
        """The full sensor's pixels per picture pixel (per side): enough for :data:`CODE_PITCH_M` on the table."""
        fovy = np.deg2rad(float(self.cfg.camera_fovy))
        view = 2 * float(self.cfg.camera_above_table) * np.tan(fovy / 2)  # the table's width in the picture (m)
        return int(np.ceil(view / int(self.cfg.camera_height) / CODE_PITCH_M))

    def code_view(self, u0: int, v0: int, width: int, height: int, binning: int = 1) -> np.ndarray:
        """The window ``width`` x ``height`` whose top-left pixel is (u0, v0) of the overhead camera's full sensor
        (:attr:`code_scale` times the picture's pixels per side), read at 1/``binning`` of its resolution (the
        window and its corner then in binned pixels), as the sensor gives it (uint8 RGB): the overhead camera's pose
        and field of view, this pick's exposure and noise."""
        if not self.codes:
            raise ValueError("this cell prints no codes (catalogue=generated prints them)")
        width, height = int(min(width, CODE_WINDOW_MAX)), int(min(height, CODE_WINDOW_MAX))
        m, d, cams = self.model.m, self.model.d, self.model.code_cams
        over, hires = cams["overhead"], cams["overhead_hires"]
        scale = self.code_scale / max(1, int(binning))
        W, H = self.sensing.width * scale, self.sensing.height * scale
        pitch = 1e-5  # any pixel pitch: MuJoCo's intrinsics are lengths on the sensor
        focal = 0.5 * H / np.tan(np.deg2rad(m.cam_fovy[over]) / 2) * pitch
        m.cam_pos[hires], m.cam_quat[hires] = m.cam_pos[over], m.cam_quat[over]
        m.cam_resolution[hires] = (width, height)
        m.cam_sensorsize[hires] = (width * pitch, height * pitch)
        cu, cv = u0 + (width - 1) / 2 - (W - 1) / 2, v0 + (height - 1) / 2 - (H - 1) / 2
        m.cam_intrinsic[hires] = (focal, focal, cu * pitch, -cv * pitch)
        mujoco.mj_camlight(m, d)
        rgb = self.sensing.renderer().render_view(d, hires, width, height)
        rz, draw = self.placement.randomizer, self.placement.pick_draw
        if rz is not None and draw is not None:
            self._code_reads += 1  # a fresh noise stream per window, from 0 at each reset (draw)
            rng = self.seeds.episode_generator("code_sensor", self._code_reads)
            rgb = rz.sense_rgb(rgb, draw, rng, window=True)
        return rgb

    @staticmethod
    def scanner_directions() -> np.ndarray:
        """[N, 3]: from the held pack toward each scanner camera (unit vectors, world frame; z down: below the pack)."""
        out = [(0.0, 0.0, -1.0)]
        for tilt in SCANNER_TILTS_DEG[1:]:
            t = np.deg2rad(tilt)
            for k in range(8):
                a = k * np.pi / 4
                out.append((np.sin(t) * np.cos(a), np.sin(t) * np.sin(a), -np.cos(t)))
        return np.array(out)

    def scan_held(self, slot: int) -> PackCode | None:
        """The interlock's scan tunnel: pictures of box ``slot``'s bottom face, the pack alone in view (it is carried
        through the tunnel), decoded; None when no camera reads a code.

        The tunnel's cameras (:meth:`scanner_directions`) look at the face's centre from :data:`SCANNER_GAP_M`; they
        are read in order of how squarely each faces the bottom face (the camera straight below first for a level
        pack), those more than 80 degrees off its normal never (they see its edge), until one decodes: a real
        tunnel reads all its cameras at once and keeps the code one of them decodes."""
        m, d = self.model.m, self.model.d
        cam = self.model.code_cams["scanner"]
        body = self.pick.box_body[slot]
        R = d.xmat[body].reshape(3, 3)
        hx, hy, hz = self.pick.slot_size[slot] / 2
        normal = -R[:, 2]  # the bottom face's outward normal (its code faces this way)
        centre = d.xpos[body] + normal * hz
        dirs = self.scanner_directions()
        cos = dirs @ normal
        order = [int(i) for i in np.argsort(-cos, kind="stable") if cos[i] > np.cos(np.deg2rad(80.0))]
        reach = float(np.hypot(hx, hy)) + 0.01
        px = int(min(SCANNER_PX_MAX, np.ceil(2 * reach / SCANNER_PITCH_M)))
        pitch = 1e-5
        focal = 0.5 * px / (reach / SCANNER_GAP_M) * pitch
        m.cam_resolution[cam] = (px, px)
        m.cam_sensorsize[cam] = (px * pitch, px * pitch)
        m.cam_intrinsic[cam] = (focal, focal, 0.0, 0.0)
        self.last_scan_cameras = 0
        for i in order:
            back = dirs[i]  # the camera's +z axis points from the pack to the camera (it looks along -z)
            side = np.cross((0.0, 1.0, 0.0), back) if abs(back[1]) < 0.9 else np.cross((1.0, 0.0, 0.0), back)
            x = side / np.linalg.norm(side)
            y = np.cross(back, x)
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, np.stack([x, y, back], axis=1).reshape(-1))
            m.cam_pos[cam] = centre + back * SCANNER_GAP_M
            m.cam_quat[cam] = quat
            mujoco.mj_camlight(m, d)
            rgb = self.sensing.renderer().render_view(d, cam, px, px, only_body=int(body))
            self.last_scan_cameras += 1
            codes = read_codes(rgb.mean(axis=2).astype(np.uint8))
            if codes:
                return codes[0]
        return None

    def fefo_verdict(self, lifted_slot: int, shows: dict[int, bool]) -> int:
        """Whether picking ``lifted_slot`` kept first-expiry-first-out among the pickable packs of the requested drug
        that are not expired (``shows``: each pickable slot, :meth:`Sensing.pickable_slots`, and whether its code
        showed, :meth:`Sensing.code_shows`, both before the attempt): 1 kept; 0 broken, an unexpired pack of an
        earlier expiry whose code showed could have been picked; 2 broken only by packs whose code did not show
        (covered: no camera above could read it); -1 it does not apply (no codes, another slot, one expiry)."""
        pickable = list(shows)
        if not self.codes or lifted_slot not in pickable:
            return -1
        today = self.pick.today
        expiry = {s: self.pack_code(s).expiry for s in pickable}
        fresh = sorted({e for e in expiry.values() if e >= today})
        if len(fresh) < 2:
            return -1
        mine = expiry[lifted_slot]
        earlier = [s for s in pickable if today <= expiry[s] < mine]
        if not earlier:
            return 1
        return 0 if any(shows[s] for s in earlier) else 2
