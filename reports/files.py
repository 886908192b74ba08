"""The report's files are written whole or not at all.

The reports layer imports none of the other penumbra packages, so this is its own copy
of `scenes.files.atomic_write` (the one every other layer uses), with the same contract:
a temporary file with a unique name in the target's folder, the mode an ordinary new
file gets, then one rename; removed on failure.
"""
from __future__ import annotations

import os
import secrets
from pathlib import Path
from typing import Callable


def write_atomic(path, write: Callable[[Path], object]) -> Path:
    """`write(tmp)` fills a temporary file beside `path` (the folder is made), which
    then replaces `path`: a reader never sees a half-written report file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    while True:  # O_EXCL: a name no other writer holds; mode 0o666 less the umask, as open() gives
        tmp = path.with_name(f".{path.stem}.{secrets.token_hex(8)}{path.suffix}")
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            break
        except FileExistsError:
            continue
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
