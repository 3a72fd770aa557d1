"""Files the harness writes are replaced whole: a run that fails half-way loses nothing already there."""
from __future__ import annotations

import contextlib
import os
import tempfile


@contextlib.contextmanager
def replacing(path: str, mode: str = "w", **open_args):
    """``with replacing(path) as f:`` writes a temporary file beside ``path`` and renames it over
    ``path`` only when the block finishes; on an exception the old file stays and the temporary
    goes. Creates the parent directory."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix="." + os.path.basename(path) + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, mode, **open_args) as f:
            yield f
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
