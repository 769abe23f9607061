"""The revisit monitor's cell history in a snapshot: compact, conservative, bounded.

Per ``block x block`` square of the map the oldest last-seen time of its ever-seen cells
(zlib + base64 of little-endian float64), at most ~150k blocks; and one bit per cell for
"ever seen". Taking the oldest is conservative: idleness is never understated after a
restore. ``remap_cells`` carries the history over to a map of another geometry.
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


def remap_cells(
    old: OccupancyGrid,
    new: OccupancyGrid,
    cell_last: FloatArray,
    cell_ever: NDArray[np.bool_],
    now_s: float,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """The cell history of ``old`` on ``new`` by world position: each cell of ``new`` takes
    the times of the ``old`` cell under its centre; cells off ``old`` start at ``now_s``.

    When both grids have the same yaw (a map re-cut, re-resolved or moved, the usual case)
    the lookup is separable: one old row per new row, one old column per new column, and a
    single gather (4000 x 4000: ~0.1 s instead of ~10 s through per-cell world positions).
    """
    if math.isclose(old.origin.yaw_rad, new.origin.yaw_rad, abs_tol=1e-12):
        return _remap_separable(old, new, cell_last, cell_ever, now_s)
    return _remap_by_position(old, new, cell_last, cell_ever, now_s)


def _remap_by_position(
    old: OccupancyGrid,
    new: OccupancyGrid,
    cell_last: FloatArray,
    cell_ever: NDArray[np.bool_],
    now_s: float,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """``remap_cells`` for any two grids, through each new cell's world position."""
    rows, cols = np.divmod(np.arange(new.rows * new.cols), new.cols)
    xs, ys = new.cells_to_world(rows, cols)
    new_last = np.full(new.rows * new.cols, now_s, dtype=np.float64)
    new_ever = np.zeros(new.rows * new.cols, dtype=np.bool_)
    cos, sin = math.cos(old.origin.yaw_rad), math.sin(old.origin.yaw_rad)
    dx, dy = xs - old.origin.x_m, ys - old.origin.y_m
    fx = (cos * dx + sin * dy) / old.resolution_m
    fy = (-sin * dx + cos * dy) / old.resolution_m
    old_rows = np.floor(old.rows - fy).astype(np.int64)
    old_cols = np.floor(fx).astype(np.int64)
    inside = (old_rows >= 0) & (old_rows < old.rows) & (old_cols >= 0) & (old_cols < old.cols)
    flat = old_rows[inside] * old.cols + old_cols[inside]
    new_last[inside] = cell_last[flat]
    new_ever[inside] = cell_ever[flat]
    return new_last, new_ever


def _remap_separable(
    old: OccupancyGrid,
    new: OccupancyGrid,
    cell_last: FloatArray,
    cell_ever: NDArray[np.bool_],
    now_s: float,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """``remap_cells`` for two grids of the same yaw (see there), by rows and columns."""
    cos, sin = math.cos(old.origin.yaw_rad), math.sin(old.origin.yaw_rad)
    dx, dy = new.origin.x_m - old.origin.x_m, new.origin.y_m - old.origin.y_m
    # the new grid's origin in the old grid's frame [m]
    shift_x, shift_y = cos * dx + sin * dy, -sin * dx + cos * dy
    gx = (np.arange(new.cols, dtype=np.float64) + 0.5) * new.resolution_m
    gy = (new.rows - np.arange(new.rows, dtype=np.float64) - 0.5) * new.resolution_m
    old_cols = np.floor((gx + shift_x) / old.resolution_m).astype(np.int64)
    old_rows = np.floor(old.rows - (gy + shift_y) / old.resolution_m).astype(np.int64)
    row_in = (old_rows >= 0) & (old_rows < old.rows)
    col_in = (old_cols >= 0) & (old_cols < old.cols)
    new_last = np.full((new.rows, new.cols), now_s, dtype=np.float64)
    new_ever = np.zeros((new.rows, new.cols), dtype=np.bool_)
    rows_in, cols_in = np.flatnonzero(row_in), np.flatnonzero(col_in)
    if rows_in.size and cols_in.size:
        # the new cells on the old map are one rectangle (floor is monotonic): two takes
        box = (slice(rows_in[0], rows_in[-1] + 1), slice(cols_in[0], cols_in[-1] + 1))
        for out, source in ((new_last, cell_last), (new_ever, cell_ever)):
            by_row = np.take(source.reshape(old.rows, old.cols), old_rows[rows_in], axis=0)
            out[box] = np.take(by_row, old_cols[cols_in], axis=1)
    return new_last.reshape(-1), new_ever.reshape(-1)
