"""Files written whole or not at all, and EXR images: the one home of both for scenes
and harness (the lowest layer that needs them).

`atomic_write` writes a file through a temporary file in the same folder and renames
it over the target (os.replace), so a reader — or a killed or concurrent writer —
never sees a torn file at the target: it holds the old content or the new. Temporary
names are unique (tempfile.mkstemp), so concurrent writers of one file do not collide;
the last rename wins.

EXR images are float32, ZIP-compressed scanline files: (H, W, 3) arrays as channel
"RGB", (H, W) arrays as "Y".
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Callable, Union

import numpy as np

PathLike = Union[str, os.PathLike]


def default_file_mode() -> int:
    """The mode `open()` gives a new file: 0o666 less the process umask. Read from
    /proc/self/status where the OS has it (Linux), without changing it: setting the umask
    to read it back races with other threads (one could create a file, or put the umask
    back, meanwhile); elsewhere by setting it and putting it back."""
    try:
        with open("/proc/self/status", encoding="ascii", errors="replace") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return 0o666 & ~int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write(path: PathLike, content: Union[bytes, str, Callable[[str], object]]) -> Path:
    """Write `path` atomically; returns it as a Path. `content`: bytes, text (UTF-8), or
    a function that writes the file whose name (a str) it is given.

    The temporary file is ``.<name>.<random>.<suffix>`` in the target's folder (which
    must exist; the suffix is kept, for writers that add theirs, like numpy.savez).
    mkstemp creates it 0o600; it gets the mode an ordinary new file would have before
    it is renamed into place. On any failure it is removed and the target is untouched."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    try:
        if callable(content):
            os.close(fd)
            content(tmp)
        else:
            with os.fdopen(fd, "wb") as f:
                f.write(content.encode("utf-8") if isinstance(content, str) else content)
        os.chmod(tmp, default_file_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


# --- EXR ---------------------------------------------------------------------------


def write_exr(path: PathLike, pixels: np.ndarray) -> None:
    """Write an (H, W, 3) array as channel "RGB" or an (H, W) one as "Y", float32,
    ZIP-compressed, atomically (`atomic_write`)."""
    import OpenEXR  # lazy: most users of scenes never touch an EXR file

    array = np.ascontiguousarray(pixels, dtype=np.float32)  # a strided view writes garbage
    if array.ndim == 3 and array.shape[2] == 3:
        channels = {"RGB": array}
    elif array.ndim == 2:
        channels = {"Y": array}
    else:
        raise ValueError(f"EXR images are (H, W, 3) or (H, W), got shape {np.shape(pixels)}")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    atomic_write(path, lambda tmp: OpenEXR.File(header, channels).write(tmp))


def read_exr(path: PathLike, rgb: bool = False) -> np.ndarray:
    """The float32 pixels of an EXR file: (H, W, 3) from channels RGB, RGBA (alpha
    dropped) or R/G/B; (H, W) from a lone Y channel — or, with `rgb`, Y repeated into
    (H, W, 3). Raises OSError when the file cannot be read, ValueError when it has none
    of those channels."""
    import OpenEXR

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise OSError(f"no such EXR file: {path}")
    try:
        channels = OpenEXR.File(path).channels()
    except Exception as exc:
        raise OSError(f"cannot read EXR {path}: {exc}") from None
    if "RGB" in channels or "RGBA" in channels:
        pixels = channels["RGB" if "RGB" in channels else "RGBA"].pixels[..., :3]
    elif all(c in channels for c in "RGB"):
        pixels = np.stack([channels[c].pixels for c in "RGB"], axis=-1)
    elif "Y" in channels:
        pixels = channels["Y"].pixels
        pixels = np.repeat(pixels[..., None], 3, axis=-1) if rgb else pixels
    else:
        raise ValueError(f"EXR {path} has no RGB or Y channels (has: {', '.join(channels)})")
    return np.ascontiguousarray(pixels, dtype=np.float32)
