"""The revisit monitor's cell history in a snapshot: compact, conservative, bounded.

Per ``block x block`` square of the map the oldest last-seen time of its ever-seen cells
(zlib + base64 of little-endian float64), at most ~150k blocks; and one bit per cell for
"ever seen". Taking the oldest is conservative: idleness is never understated after a
restore.
"""

from __future__ import annotations

import base64
import math
import zlib

import numpy as np
from numpy.typing import NDArray

from fare_patrol.planner.grid import OccupancyGrid

FloatArray = NDArray[np.float64]
MAX_BLOCKS = 150_000
MAX_BLOCK = 64


def encode_floats(values: FloatArray) -> str:
    return base64.b64encode(zlib.compress(values.astype("<f8").tobytes(), 1)).decode("ascii")


def decode_floats(text: str, count: int) -> FloatArray:
    raw = zlib.decompress(base64.b64decode(text))
    values = np.frombuffer(raw, dtype="<f8").astype(np.float64)
    if values.size != count:
        raise ValueError(f"expected {count} values, got {values.size}")
    return values


def snapshot_block(grid: OccupancyGrid) -> int:
    """Block size for persisting cell times: at most ~``MAX_BLOCKS`` blocks."""
    return max(1, math.ceil(math.sqrt(grid.rows * grid.cols / MAX_BLOCKS)))


def cell_blocks(
    grid: OccupancyGrid,
    cell_last: FloatArray,
    cell_ever: NDArray[np.bool_],
    start_s: float,
    block: int,
) -> FloatArray:
    """Per ``block x block`` square: the oldest last-seen time of its ever-seen cells;
    squares with no ever-seen cell get ``start_s``."""
    block_rows, block_cols = -(-grid.rows // block), -(-grid.cols // block)
    pad_cols = block_cols * block - grid.cols
    values = cell_last.reshape(grid.shape)
    ever = cell_ever.reshape(grid.shape)
    blocks = np.empty((block_rows, block_cols), dtype=np.float64)
    # one band of block rows at a time: small temporaries, no map-sized allocation
    for band_index in range(block_rows):
        top = band_index * block
        band = np.where(ever[top : top + block], values[top : top + block], np.inf)
        if pad_cols:
            band = np.pad(band, ((0, 0), (0, pad_cols)), constant_values=np.inf)
        blocks[band_index] = band.reshape(band.shape[0], block_cols, block).min(axis=(0, 2))
    blocks[~np.isfinite(blocks)] = start_s
    flat: FloatArray = blocks.reshape(-1)
    return flat


def encode_cells(
    grid: OccupancyGrid, cell_last: FloatArray, cell_ever: NDArray[np.bool_], start_s: float
) -> dict[str, object]:
    """The snapshot fields ``cell_block``, ``cell_last_seen_s`` and ``cell_ever_seen``."""
    block = snapshot_block(grid)
    packed = zlib.compress(np.packbits(cell_ever).tobytes(), 1)
    return {
        "cell_block": block,
        "cell_last_seen_s": encode_floats(cell_blocks(grid, cell_last, cell_ever, start_s, block)),
        "cell_ever_seen": base64.b64encode(packed).decode("ascii"),
    }


def decode_cells(
    grid: OccupancyGrid, snapshot: dict[str, object], shift_s: float, start_s: float
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Per cell ``(last_seen_s, ever_seen)`` from ``encode_cells``' fields, times shifted by
    ``shift_s``; cells never seen get ``start_s``. ``ValueError`` (or ``KeyError``,
    ``TypeError``, ``zlib.error``) when the fields do not fit ``grid``."""
    count = grid.rows * grid.cols
    block = int(str(snapshot["cell_block"]))
    if not 1 <= block <= MAX_BLOCK:
        raise ValueError(f"cell_block {block} out of range")
    block_rows, block_cols = -(-grid.rows // block), -(-grid.cols // block)
    blocks = decode_floats(str(snapshot["cell_last_seen_s"]), block_rows * block_cols)
    blocks = blocks.reshape(block_rows, block_cols) + shift_s
    raw = zlib.decompress(base64.b64decode(str(snapshot["cell_ever_seen"])))
    cell_ever = np.unpackbits(np.frombuffer(raw, np.uint8))[:count].astype(np.bool_)
    if cell_ever.size != count:
        raise ValueError("cell_ever_seen has the wrong size")
    per_cell = np.repeat(np.repeat(blocks, block, axis=0), block, axis=1)
    cell_last = np.where(cell_ever, per_cell[: grid.rows, : grid.cols].reshape(-1), start_s)
    return cell_last.astype(np.float64), cell_ever
