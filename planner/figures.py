"""Helpers every picture and figure text shares: PNG writing, round ticks, durations.

* ``write_png(image, path)``: writes a PNG, creating the folder; OpenCV reports a failure by
  returning False, which becomes ``OSError`` naming the path.
* ``nice_step(span, count)`` / ``nice_ticks(low, high, count)`` / ``format_tick``: 1-2-2.5-5 x
  10^k steps giving about ``count`` intervals.
* ``format_duration(value_s, decimals)``: ``12.5 s``, ``3.4 min`` from two minutes, ``1.25 h``
  from an hour (hours with one more decimal); ``missing`` (``-``) for ``None`` or a
  non-finite value.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

MINUTES_FROM_S = 120.0
HOURS_FROM_S = 3600.0


def write_png(image: NDArray[np.uint8], path: str | Path) -> Path:
    """Write ``image`` as PNG, creating the folder; raises ``OSError`` with the path on failure."""
    target = Path(path)
    if target.suffix.lower() != ".png":
        raise OSError(f"{target}: the image file name must end in .png")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise OSError(f"{target}: cannot create the folder ({error.strerror})") from None
    if not cv2.imwrite(str(target), image):
        raise OSError(f"{target}: cannot write the PNG (cv2.imwrite failed)")
    return target


def nice_step(span: float, count: int) -> float:
    """A 1-2-2.5-5 x 10^k step giving about ``count`` intervals over ``span``."""
    raw = max(span, 1e-9) / max(count, 1)
    power = 10.0 ** math.floor(math.log10(raw))
    for factor in (1.0, 2.0, 2.5, 5.0, 10.0):
        if factor * power >= raw:
            return factor * power
    return 10.0 * power


def nice_ticks(low: float, high: float, count: int = 6) -> list[float]:
    """Round tick values (``nice_step``) covering ``[low, high]`` (at most 50)."""
    if not (math.isfinite(low) and math.isfinite(high)) or high <= low:
        return [low]
    step = nice_step(high - low, count)
    value = math.ceil(low / step) * step
    ticks: list[float] = []
    while value <= high + 1e-9 * step and len(ticks) < 50:
        ticks.append(round(value, 10))
        value += step
    return ticks


def format_tick(value: float, step: float) -> str:
    """``value`` with as many decimals as the tick ``step`` needs (0.25 -> two, 2.5 -> one)."""
    decimals = next((d for d in range(7) if math.isclose(round(step, d), step)), 6)
    return f"{value:.{decimals}f}"


def format_duration(value_s: float | None, decimals: int = 1, missing: str = "-") -> str:
    """A duration for people to read (see the module docstring); ``missing`` for none."""
    if value_s is None or not math.isfinite(value_s):
        return missing
    if abs(value_s) >= HOURS_FROM_S:
        return f"{value_s / 3600:.{decimals + 1}f} h"
    if abs(value_s) >= MINUTES_FROM_S:
        return f"{value_s / 60:.{decimals}f} min"
    return f"{value_s:.{decimals}f} s"
