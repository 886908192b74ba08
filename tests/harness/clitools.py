"""Helpers shared by the `penumbra` command-line tests."""
from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scenes.loader import LIBRARY_DIR

#: Small enough to keep every render in the suite cheap.
W, H = 32, 24


@dataclass
class Result:
    rc: int
    out: str
    err: str
    args: tuple = ()

    def json(self):
        return json.loads(self.out)


def assert_user_error(result: Result, *mentions: str) -> str:
    """Exit code 2, nothing on stdout, exactly one `penumbra: error:` line on stderr that
    names each of `mentions`, no traceback. Returns the message line. With --json among
    the arguments: nothing on stderr, and stdout one JSON object {"error", "file", "key"}
    whose error is that line's message (returned as the line would read)."""
    if "--json" in result.args:
        assert result.rc == 2 and result.err == "", (result.rc, result.err)
        lines = result.out.splitlines()
        assert len(lines) == 1, result.out
        error = json.loads(lines[0])
        assert set(error) == {"error", "file", "key"} and isinstance(error["error"], str), error
        assert "\n" not in error["error"] and len(error["error"]) > 5, error
        for m in mentions:
            assert m in error["error"], (m, error)
        return "penumbra: error: " + error["error"]
    assert result.rc == 2, (result.rc, result.err)
    assert result.out == "", result.out
    lines = result.err.splitlines()
    assert len(lines) == 1, result.err
    line = lines[0]
    assert result.err == line + "\n", repr(result.err)
    assert line.startswith("penumbra: error: "), line
    assert len(line) > len("penumbra: error: ") + 5, line
    assert "Traceback" not in result.err
    for m in mentions:
        assert m in line, (m, line)
    return line


def library_toml(name: str) -> Path:
    return LIBRARY_DIR / f"{name}.toml"


def copy_scene(name: str, dest: Path, *, with_meshes: bool = True) -> Path:
    """A copy of library scene `name` in `dest` (and its meshes/ folder if asked)."""
    dest.mkdir(parents=True, exist_ok=True)
    path = dest / f"{name}.toml"
    shutil.copyfile(library_toml(name), path)
    if with_meshes:
        shutil.copytree(LIBRARY_DIR / "meshes", dest / "meshes", dirs_exist_ok=True)
    return path


def mutate(src: Path, dest: Path, old: bytes, new: bytes) -> Path:
    """Write `src` to `dest` with the single occurrence of `old` replaced by `new`."""
    raw = src.read_bytes()
    assert raw.count(old) == 1, (src, old)
    dest.write_bytes(raw.replace(old, new))
    return dest


def read_exr(path) -> np.ndarray:
    """The RGB channel of an EXR file as an array."""
    import OpenEXR

    with OpenEXR.File(str(path)) as f:
        return np.array(f.channels()["RGB"].pixels)


def read_png(path):
    """(format, mode, size, info, pixels as an (H, W, 3) uint8 array) of a PNG."""
    from PIL import Image

    with Image.open(path) as im:
        im.load()
        return im.format, im.mode, im.size, dict(im.info), np.asarray(im).copy()


def listing(folder: Path) -> list[str]:
    """Every entry under `folder`, hidden ones included, relative and sorted."""
    return sorted(str(p.relative_to(folder)) for p in Path(folder).rglob("*"))
