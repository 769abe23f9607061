"""Map-file change detection: ``MapWatcher`` and the content digests it compares.

Change detection (``MapWatcher``): a cheap ``stat`` pre-check (mtime_ns and size of the YAML
and its image) and, only when that changed, the sha256 of the YAML bytes and the image bytes
(``map_digest``); a touch that leaves the content alone triggers nothing, and an edit that
keeps mtime and size is caught by the next real change (the content hash is authoritative).
``ZonesWatcher`` does the same for a zones file and its mask (``zones_digest``).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import yaml


def _named_file(yaml_path: Path, key: str) -> Path | None:
    """The file a YAML names under ``key`` (relative to the YAML's folder), if readable."""
    try:
        meta = yaml.safe_load(yaml_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError, RecursionError):
        return None
    name = meta.get(key) if isinstance(meta, dict) else None
    if not isinstance(name, str):
        return None
    path = Path(name)
    return path if path.is_absolute() else yaml_path.parent / path


def _image_path(yaml_path: Path) -> Path | None:
    return _named_file(yaml_path, "image")


def map_digest(yaml_path: str | Path) -> str:
    """sha256 of the map YAML bytes, a NUL, and the image bytes (empty if unreadable)."""
    path = Path(yaml_path)
    digest = hashlib.sha256()
    try:
        digest.update(path.read_bytes())
    except OSError:
        return ""
    digest.update(b"\0")
    image = _image_path(path)
    if image is not None:
        try:
            with image.open("rb") as handle:
                while chunk := handle.read(1 << 20):
                    digest.update(chunk)
        except OSError:
            pass
    return digest.hexdigest()


def zones_digest(zones_path: str | Path | None) -> str:
    """sha256 of a zones YAML's bytes, a NUL and its mask's ``map_digest`` (empty without
    zones or when unreadable): what a cached plan's zones are compared by."""
    if zones_path is None:
        return ""
    path = Path(zones_path)
    try:
        digest = hashlib.sha256(path.read_bytes())
    except OSError:
        return ""
    mask = _named_file(path, "mask")
    digest.update(b"\0" + (map_digest(mask) if mask is not None else "").encode())
    return digest.hexdigest()


def image_sha256(yaml_path: str | Path) -> str:
    """sha256 of the map's image file (what ``planner.map_io.load_map`` puts in
    ``grid.sha256``); empty if unreadable."""
    image = _image_path(Path(yaml_path))
    if image is None:
        return ""
    digest = hashlib.sha256()
    try:
        with image.open("rb") as handle:
            while chunk := handle.read(1 << 20):
                digest.update(chunk)
    except OSError:
        return ""
    return digest.hexdigest()


def _stat_key(path: Path | None) -> tuple[int, int] | None:
    if path is None:
        return None
    try:
        info = path.stat()
    except OSError:
        return None
    return (info.st_mtime_ns, info.st_size)


class MapWatcher:
    """Tells when a map's content changed: stat pre-check, then the sha256 of the content."""

    def __init__(self, yaml_path: str | Path, digest: str | None = None) -> None:
        self.path = Path(yaml_path)
        self._stat = self._stats()
        self.digest = digest if digest is not None else self._digest()
        self.checks = 0
        self.hashes = 0

    def _stats(self) -> tuple[object, ...]:
        return (_stat_key(self.path), _stat_key(_image_path(self.path)))

    def _digest(self) -> str:
        return map_digest(self.path)

    def check(self) -> bool:
        """True once per content change since the last call (or construction)."""
        self.checks += 1
        stats = self._stats()
        if stats == self._stat:
            return False
        self._stat = stats
        self.hashes += 1
        digest = self._digest()
        if digest == self.digest:
            return False
        self.digest = digest
        return True


class ZonesWatcher(MapWatcher):
    """``MapWatcher`` of a zones file: the file, its mask YAML and the mask image."""

    def _stats(self) -> tuple[object, ...]:
        mask = _named_file(self.path, "mask")
        image = _image_path(mask) if mask is not None else None
        return (_stat_key(self.path), _stat_key(mask), _stat_key(image))

    def _digest(self) -> str:
        return zones_digest(self.path)
