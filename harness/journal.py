"""The journal of finished units of `penumbra run` (for `--resume`).

Each finished unit is journalled under DIR/.partial/ (records as JSON, images as npz,
each written atomically; the JSON marks the unit done), stamped with the suite's
fingerprint; `--resume` continues from the journalled units of the same suite only.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from scenes.files import atomic_write

from .plan import Unit
from .suite import Suite, fingerprint

PARTIAL = ".partial"


def journal_dir(out: Path, suite: Suite, resume: bool) -> Path:
    """DIR/.partial for this suite: kept on resume (same suite only), else started anew."""
    journal = out / PARTIAL
    stamp = journal / "suite.txt"
    mine = fingerprint(suite)
    if resume and journal.is_dir():
        theirs = stamp.read_text().strip() if stamp.exists() else ""
        if theirs != mine:
            raise ResumeError(f"--resume: {journal} holds a partial run of a different suite or settings "
                              "(run without --resume to start over)")
        return journal
    shutil.rmtree(journal, ignore_errors=True)
    journal.mkdir(parents=True)
    stamp.write_text(mine + "\n")
    return journal


class ResumeError(ValueError):
    """--resume cannot continue this folder (one line)."""


def save_unit(journal: Path, unit: Unit, results) -> None:
    """Atomically journal a finished unit: records (JSON) + images (npz)."""
    arrays = {f"{i}/{name}": a for i, _, images in results for name, a in images.items()}
    atomic_write(journal / f"{unit.key}.npz", lambda tmp: np.savez(tmp, **arrays))
    text = json.dumps([[i, record] for i, record, _ in results], allow_nan=False, default=json_default)
    atomic_write(journal / f"{unit.key}.json", text)  # the json marks the unit done


def load_unit(journal: Path, unit: Unit):
    """A journalled unit's results, or None."""
    path = journal / f"{unit.key}.json"
    if not path.exists() or not (journal / f"{unit.key}.npz").exists():
        return None
    entries = json.loads(path.read_text())
    images = load_images(journal, unit)
    return [(i, record, images.get(i, {})) for i, record in entries]


def load_images(journal: Path, unit: Unit) -> dict[int, dict]:
    """A journalled unit's images: case index → {name: array} ({} for a unit not there)."""
    path = journal / f"{unit.key}.npz"
    if not path.exists():
        return {}
    images: dict = {}
    with np.load(path) as z:
        for name in z.files:
            i, key = name.split("/", 1)
            images.setdefault(int(i), {})[key] = z[name]
    return images


def json_default(value):
    """numpy scalars for json.dumps (records hold a few)."""
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.bool_):
        return bool(value)
    raise TypeError(f"not JSON serializable: {type(value).__name__}")
