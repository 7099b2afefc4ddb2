"""Atomic file writes: each file is written whole under a temporary name, then renamed over its
path, so a reader (or a resumed job) never sees half a file, and an interrupted write keeps the old one."""

from __future__ import annotations

import csv
import json
import os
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
