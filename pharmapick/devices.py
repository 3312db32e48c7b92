"""Where the networks run: ``trainer.device`` for the learner and the planner's ``device=``.

``auto`` is cuda when torch sees a GPU, else cpu. Collection, perception and the simulator always run on the CPU.
"""

from __future__ import annotations

import torch

__all__ = ["DEVICES", "resolve_device"]

DEVICES: tuple[str, ...] = ("auto", "cpu", "cuda")
"""The choices of ``trainer.device`` and of the planner's ``device=``."""


def resolve_device(device: str | torch.device) -> torch.device:
    """``auto`` -> cuda when available, else cpu; ``cpu`` / ``cuda`` / ``cuda:N`` as given; cuda where torch sees no
    GPU, or anything else: a one-line ValueError."""
    text = str(device)
    if text == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if text != "cpu" and not (text == "cuda" or (text.startswith("cuda:") and text[5:].isdigit())):
        raise ValueError(f"device={text!r}: must be one of {', '.join(DEVICES)} (or cuda:N)")
    if text.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device={text}: torch sees no CUDA device here; use cpu or auto")
    return torch.device(text)
