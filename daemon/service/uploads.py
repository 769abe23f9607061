"""Operator map uploads: checked before anything is planned, stored inside the state directory.

``check_upload`` decodes a ``MapUpload``, base64-decodes its image, checks its size against
the limit and that its first bytes are the declared format's magic (PGM ``P2``/``P5``, the PNG
signature), so a declared format never hides another decoder's input, and picks where the
map will be saved (``upload_path``: ``<state_dir>/maps/<name>.yaml``, nothing else). A refusal
is counted on the map decoder (-> the ``bad_input`` alert) and comes back as one line.
The map itself is validated and planned in the replanner's worker.
"""

from __future__ import annotations

import base64
import binascii
from dataclasses import dataclass
from pathlib import Path

from fare_patrol.daemon.protocol import Decoder, MapUpload

UPLOAD_MAGICS: dict[str, tuple[bytes, ...]] = {
    "pgm": (b"P2", b"P5"),
    "png": (b"\x89PNG\r\n\x1a\n",),
}
"""``MapUpload.image_format`` -> the magic bytes its image must start with."""


@dataclass(frozen=True, slots=True)
class AcceptedUpload:
    """An upload that passed the checks: what to plan and where to save the map."""

    name: str
    yaml_text: str
    image: bytes
    target: Path


def image_kind(image: bytes) -> str:
    """A short name for what an image's first bytes look like (for the refusal message)."""
    if image[:2] in (b"P2", b"P5"):
        return "PGM"
    if image[:2] in (b"P3", b"P6"):
        return "PPM"
    if image.startswith(b"\x89PNG"):
        return "PNG"
    return f"something else (starts with {image[:8]!r})"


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


def check_upload(
    decoder: Decoder[MapUpload], payload: bytes, *, max_bytes: int, state_dir: Path
) -> AcceptedUpload | str:
    """The accepted upload, or the one-line reason it was refused."""
    upload = decoder.decode(payload)
    if upload is None:
        return f"rejected: {decoder.last_error}"
    try:
        image = base64.b64decode(upload.image_b64, validate=True)
    except (binascii.Error, ValueError):
        return _refuse(decoder, "invalid", "image_b64 is not base64")
    if len(image) > max_bytes:
        return _refuse(decoder, "oversized", f"image of {len(image)} bytes > {max_bytes}")
    if not image.startswith(UPLOAD_MAGICS[upload.image_format]):
        found = image_kind(image)
        detail = f"image_format {upload.image_format!r} but the image bytes are {found}"
        return _refuse(decoder, "invalid", detail)
    try:
        target = upload_path(state_dir, upload.name)
        target.parent.mkdir(parents=True, exist_ok=True)
    except (ValueError, OSError) as error:
        return f"rejected: {error}"
    return AcceptedUpload(upload.name, upload.yaml_text, image, target)


def _refuse(decoder: Decoder[MapUpload], reason: str, detail: str) -> str:
    decoder.reject(reason, f"upload: {detail}")
    return f"rejected: {detail}"
