"""Atomic file writes: each file is written whole under a temporary name, then renamed over its
path, so a reader (or a resumed job) never sees half a file, and an interrupted write keeps the old one.

Recovery never replaces: a file set aside goes to a name nothing holds (:func:`set_aside`), and a
writer that cannot recover from a failed write (HDF5) first asks whether its bytes fit (:func:`no_room`).
"""

from __future__ import annotations

import csv
import itertools
import json
import os
import resource
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path


def write_atomic(path: Path, write: Callable[[Path], object]) -> None:
    """``write(tmp)`` then rename ``tmp`` over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial")
    write(tmp)
    os.replace(tmp, path)


def write_json(path: Path, value, indent: int = 1) -> None:
    write_atomic(path, lambda tmp: tmp.write_text(json.dumps(value, indent=indent)))


def write_csv(path: Path, rows: Sequence[dict], fields: Sequence[str] | None = None) -> None:
    """``rows`` under a header of ``fields`` (default: the first row's keys)."""
    def write(tmp: Path) -> None:
        with open(tmp, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(fields or rows[0]))
            writer.writeheader()
            writer.writerows(rows)

    write_atomic(path, write)


def set_aside(path: Path, suffix: str, announce: Callable[[Path], object]) -> Path:
    """Move the file ``path`` to the first of ``<path><suffix>``, ``<path><suffix>.1``, ... that
    nothing holds, and return it; ``announce(aside)`` is called before the move, so a process killed
    during it has already said where the bytes are going.

    A hard link then an unlink: the link fails on a name that is taken (a rename would replace it),
    and a kill between the two leaves the bytes under both names.
    """
    path = Path(path)
    for n in itertools.count():
        aside = path.with_name(path.name + suffix + (f".{n}" if n else ""))
        if os.path.lexists(aside):
            continue
        announce(aside)
        try:
            os.link(path, aside)
        except FileExistsError:  # taken since it was looked at
            continue
        os.unlink(path)
        return aside


def no_room(path: Path, size: int) -> str:
    """Why ``size`` more bytes at the end of the file ``path`` would not fit (the file size limit,
    ``ulimit -f``, or the free space of its disk); "" when they fit."""
    path = Path(path)
    end = (path.stat().st_size if path.exists() else 0) + size
    limit = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
    if limit != resource.RLIM_INFINITY and end > limit:
        return f"the file size limit is {limit / 1e6:.1f} MB (ulimit -f)"
    free = shutil.disk_usage(path.parent).free
    if size > free:
        return f"its disk has {free / 1e6:.1f} MB free"
    return ""
