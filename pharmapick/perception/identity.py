"""Which detected pack is the requested SKU: its printed code first, its appearance where no code of it shows.

:class:`PackIdentifier` is what :class:`~pharmapick.perception.transforms.CandidateRegions` calls (``identify``) on a
coded catalogue. It asks the :class:`~pharmapick.perception.codes.CodeIdentifier` (one pass over the view's codes,
FEFO among the packs whose code reads as the SKU). Only when no code of the requested SKU reads (``code_unread``:
its code is covered, tilted away or too small) it matches the packs whose code did not read against the master data
of the SKUs the tote holds (its manifest, as the warehouse system knows it:
:class:`~pharmapick.perception.appearance.AppearanceMatcher`) and picks the clearest accepted guess. A guess never
dispenses: the interlock's scanner reads the lifted pack's code and a mismatch is put back
(:mod:`pharmapick.sim.interlock`), and FEFO cannot be kept for a pack whose code was not read (its lot is unknown
until the scan).

:attr:`PackIdentifier.last_reads` says what identity made of every detection of the last request
(:class:`~pharmapick.perception.codes.CodeRead` with ``source`` ``"code"``, ``"appearance"`` or None), e.g. for the
annotated frames.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from pharmapick.perception.appearance import AppearanceMatcher
from pharmapick.perception.codes import CodeIdentifier, CodeRead
from pharmapick.perception.detectors import Detection, Frame
from pharmapick.perception.transforms import PerceptionStatus, visible_face

__all__ = ["PackIdentifier"]

Manifest = Callable[[], Sequence[int]]
"""``manifest() -> catalogue indices`` of the SKUs the tote holds now (the warehouse system's record of it)."""


class PackIdentifier:
    """Identity by code, then by appearance (module docstring); ``manifest`` None: by code only."""

    def __init__(self, codes: CodeIdentifier, manifest: Manifest | None = None):
        self.codes = codes
        self.manifest = manifest
        self.last_reads: list[CodeRead] = []
        self._matchers: dict[tuple[int, ...], AppearanceMatcher] = {}

    def __getattr__(self, name: str):
        """Everything else is the code reader's (its view reads, windows, today, catalogue, ...)."""
        if name == "codes":  # not set yet (unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.codes, name)

    def matcher(self, manifest: Sequence[int]) -> AppearanceMatcher:
        """The appearance matcher of a manifest (kept per manifest: a tote's references are built once)."""
        key = tuple(sorted({int(s) for s in manifest}))
        if key not in self._matchers:
            if len(self._matchers) > 64:
                self._matchers.clear()
            self._matchers[key] = AppearanceMatcher(self.codes.catalogue, key)
        return self._matchers[key]

    def __call__(self, frame: Frame, dets: list[Detection], drug: int) -> tuple[Detection | None, int]:
        """(the detection to pick, status): by code (FEFO), else the clearest accepted appearance guess."""
        target, status = self.codes(frame, dets, drug)
        self.last_reads = list(self.codes.last_reads)
        if status != PerceptionStatus.CODE_UNREAD or self.manifest is None or not dets:
            return target, status
        manifest = [int(s) for s in self.manifest()]
        if int(drug) not in manifest:
            return target, status
        matcher = self.matcher(manifest)
        masks = [visible_face(frame, d) for d in dets]
        read = {r.index: r for r in self.last_reads if r.code is not None}
        known = {i: r.drug for i, r in read.items() if r.drug is not None}
        matcher.illuminant(frame, dets, masks, known=known)
        for i, score in matcher.rank(frame, dets, drug, masks):
            if i in read:  # its code read (as another SKU, or an expired lot of this one): the code decides
                continue
            if not matcher.accepted(drug, i, score):
                break  # best first: the rest are less clear
            # the code reader's reads are one per detection, in detection order
            self.last_reads[i] = CodeRead(i, None, int(drug), self.codes.catalogue[drug].name, "appearance")
            return dets[i], PerceptionStatus.OK
        return target, status
