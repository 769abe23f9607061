"""Make an sdist byte-for-byte reproducible (setuptools stamps it with the build time).

Rewrites each ``.tar.gz`` given: members in name order, every mtime set to
``$SOURCE_DATE_EPOCH``, owners cleared, the gzip header's time fixed. The files' contents are
untouched. ``make dist`` runs it after ``python -m build``.

Usage: ``SOURCE_DATE_EPOCH=... python .ci/normalize_sdist.py dist/*.tar.gz``
"""

from __future__ import annotations

import gzip
import io
import os
import sys
import tarfile
from pathlib import Path


def normalize(path: Path, epoch: int) -> None:
    with tarfile.open(path, "r:gz") as source:
        members = sorted(source.getmembers(), key=lambda member: member.name)
        contents = {
            member.name: source.extractfile(member).read()  # type: ignore[union-attr]
            for member in members
            if member.isfile()
        }
    raw = io.BytesIO()
    with tarfile.open(fileobj=raw, mode="w", format=tarfile.PAX_FORMAT) as target:
        for member in members:
            member.mtime = epoch
            member.uid = member.gid = 0
            member.uname = member.gname = ""
            member.pax_headers = {}
            data = contents.get(member.name)
            target.addfile(member, io.BytesIO(data) if data is not None else None)
    with (
        path.open("wb") as handle,
        gzip.GzipFile(
            filename="", mode="wb", fileobj=handle, mtime=epoch, compresslevel=9
        ) as packed,
    ):
        packed.write(raw.getvalue())


def main(argv: list[str]) -> int:
    epoch = int(os.environ.get("SOURCE_DATE_EPOCH", "0"))
    for name in argv[1:]:
        normalize(Path(name), epoch)
        print(f"normalize_sdist: {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
