"""Operator map uploads: where an accepted upload is stored (inside the state directory only)."""

from __future__ import annotations

from pathlib import Path


def upload_path(state_dir: Path, name: str) -> Path:
    """Where an uploaded map named ``name`` is saved: ``<state_dir>/maps/<name>.yaml``.

    Raises ``ValueError`` for a name that would leave the state directory.
    """
    if not name or name in (".", "..") or "/" in name or "\\" in name or "\0" in name:
        raise ValueError(f"map name {name!r} is not a plain file name")
    root = (Path(state_dir) / "maps").resolve()
    target = (root / f"{name}.yaml").resolve()
    if target.parent != root:
        raise ValueError(f"map name {name!r} leaves the state directory")
    return target
