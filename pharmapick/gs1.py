"""GS1 identity of a pack: GTINs with their check digit, the element string of an EU medicine pack's DataMatrix
(AI 01 GTIN, 17 expiry, 10 batch, 21 serial) and the symbol itself, written and read with zxing-cpp.

Used on both sides of the cell: the simulation prints each pack's code on its faces (:mod:`pharmapick.sim.task`),
and perception and the interlock's scanner read it back from rendered pixels only. Dates are ISO strings
(``YYYY-MM-DD``) outside this module and ``YYMMDD`` inside the code, as GS1 writes them.
"""

from __future__ import annotations

import datetime as _dt
import re
from dataclasses import dataclass

import numpy as np

__all__ = ["PackCode", "check_digit", "datamatrix", "gtin_problem", "make_gtin", "read_codes", "read_codes_at"]

_AI = re.compile(r"\((\d{2})\)([^()]*)")
_BATCH = re.compile(r"^[!-~]{1,20}$")
"""GS1 AI (10) and (21): 1-20 characters of the GS1 subset; we keep to printable ASCII without spaces."""


def check_digit(body: str) -> int:
    """The GS1 mod-10 check digit of a GTIN's digits without it (weights 3, 1, 3, ... from the right)."""
    total = sum(int(c) * (3 if i % 2 == 0 else 1) for i, c in enumerate(reversed(body)))
    return (10 - total % 10) % 10


def gtin_problem(gtin: str) -> str | None:
    """Why ``gtin`` is not a valid GTIN-8/12/13/14 (digits, length, check digit), or None."""
    if not isinstance(gtin, str) or not gtin.isdigit():
        return f"GTIN {gtin!r} must be a string of digits"
    if len(gtin) not in (8, 12, 13, 14):
        return f"GTIN {gtin!r} has {len(gtin)} digits (8, 12, 13 or 14)"
    want = check_digit(gtin[:-1])
    if int(gtin[-1]) != want:
        return f"GTIN {gtin!r} has check digit {gtin[-1]}, expected {want}"
    return None


def make_gtin(prefix: str, number: int) -> str:
    """A GTIN-13 from a company prefix and an item number (zero-padded to 12 digits), with its check digit."""
    body = f"{prefix}{int(number):0{12 - len(prefix)}d}"
    if len(body) != 12:
        raise ValueError(f"prefix {prefix!r} and item number {number} do not fit 12 digits")
    return body + str(check_digit(body))


def _yymmdd(iso: str) -> str:
    return _dt.date.fromisoformat(iso).strftime("%y%m%d")


@dataclass(frozen=True)
class PackCode:
    """What a pack's DataMatrix says: GTIN-14, expiry (ISO date), batch and serial."""

    gtin: str
    expiry: str
    batch: str
    serial: str

    def element_string(self) -> str:
        """The human-readable element string, ``(01)...(17)YYMMDD(10)...(21)...``."""
        return f"(01){self.gtin.zfill(14)}(17){_yymmdd(self.expiry)}(10){self.batch}(21){self.serial}"

    def expired(self, today: str) -> bool:
        """True when the pack's expiry date lies before ``today`` (ISO date): it may not be dispensed."""
        return self.expiry < today

    @classmethod
    def parse(cls, text: str) -> PackCode:
        """Parse an element string as zxing-cpp gives it (HRI text, ``(01)...``); ValueError when a field is
        missing or malformed."""
        fields = dict(_AI.findall(text))
        missing = [ai for ai in ("01", "17", "10", "21") if ai not in fields]
        if missing:
            raise ValueError(f"GS1 code {text!r} lacks AI(s) {', '.join(missing)}")
        problem = gtin_problem(fields["01"])
        if problem is not None or len(fields["01"]) != 14:
            raise ValueError(f"GS1 code {text!r}: {problem or 'AI 01 must hold 14 digits'}")
        d = fields["17"]
        try:
            expiry = _dt.date(2000 + int(d[:2]), int(d[2:4]), int(d[4:6])).isoformat()
        except ValueError:
            raise ValueError(f"GS1 code {text!r}: expiry {d!r} is not a YYMMDD date") from None
        return cls(gtin=fields["01"], expiry=expiry, batch=fields["10"], serial=fields["21"])

    def problem(self) -> str | None:
        """Why this code cannot be printed (GTIN, date, batch or serial), or None."""
        problem = gtin_problem(self.gtin)
        if problem:
            return problem
        try:
            _dt.date.fromisoformat(self.expiry)
        except (TypeError, ValueError):
            return f"expiry {self.expiry!r} is not an ISO date (YYYY-MM-DD)"
        for name, value in (("batch", self.batch), ("serial", self.serial)):
            if not _BATCH.match(str(value)):
                return f"{name} {value!r} must be 1-20 printable characters without spaces"
        return None


def _zxing():
    import zxingcpp  # imported on first use: the package's core paths do not need it

    return zxingcpp


def datamatrix(code: PackCode) -> np.ndarray:
    """The GS1 DataMatrix of ``code`` as uint8 [n, n] (0 black, 255 white), one pixel per module, with a one-module
    white quiet zone around it (zxing-cpp's writer, FNC1 first: a real GS1 symbol, symbology ]d2)."""
    problem = code.problem()
    if problem:
        raise ValueError(f"cannot print pack code: {problem}")
    zx = _zxing()
    symbol = zx.create_barcode(code.element_string(), zx.BarcodeFormat.DataMatrix, gs1=True)
    return np.ascontiguousarray(np.asarray(symbol.to_image(scale=1), dtype=np.uint8))


def read_codes(gray: np.ndarray) -> list[PackCode]:
    """The GS1 DataMatrix codes zxing-cpp decodes in an 8-bit grey image, in reading order; symbols that decode
    but are not a valid pack code are left out (they identify nothing)."""
    return [code for code, _ in read_codes_at(gray)]


def read_codes_at(gray: np.ndarray) -> list[tuple[PackCode, tuple[float, float]]]:
    """:func:`read_codes` with each symbol's centre in the image (x, y pixels): where the code is printed."""
    zx = _zxing()
    image = np.ascontiguousarray(gray, dtype=np.uint8)
    out = []
    symbols = zx.read_barcodes(image, formats=zx.BarcodeFormat.DataMatrix)
    if not symbols:  # a second binarizer: the local-average one misses codes next to large uniform panels
        symbols = zx.read_barcodes(image, formats=zx.BarcodeFormat.DataMatrix, binarizer=zx.Binarizer.GlobalHistogram)
    for symbol in symbols:
        if not symbol.valid or symbol.content_type != zx.ContentType.GS1:
            continue
        try:
            code = PackCode.parse(symbol.text)
        except ValueError:
            continue
        corners = [symbol.position.top_left, symbol.position.top_right, symbol.position.bottom_right]
        corners.append(symbol.position.bottom_left)
        out.append((code, (sum(c.x for c in corners) / 4.0, sum(c.y for c in corners) / 4.0)))
    return out
