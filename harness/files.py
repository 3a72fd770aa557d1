"""Files the harness writes are replaced whole: a run that fails half-way loses nothing already there."""
from __future__ import annotations

import contextlib
import os
import tempfile


def _umask() -> int:
    mask = os.umask(0o022)  # reading the umask means setting it; put it straight back
    os.umask(mask)
    return mask


@contextlib.contextmanager
def replacing(path: str, mode: str = "w", **open_args):
    """``with replacing(path) as f:`` writes a temporary file beside ``path`` and renames it over
    ``path`` only when the block finishes; on an exception the old file stays and the temporary
    goes. Creates the parent directory. The file gets the permissions ``open`` would give it
    (0666 less the umask), not ``mkstemp``'s private 0600. The temporary is hidden and ends in
    ``.tmp``, so no glob of the real name's extension picks it up."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix="." + os.path.basename(path) + ".", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, mode, **open_args) as f:
            yield f
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def write_lines_and_json(path: str, lines: list[str], rows) -> None:
    """A benchmark's printed ``lines`` to ``path`` and its ``rows`` as JSON beside it (``path``
    with the extension .json), each replaced whole."""
    import json
    with replacing(path) as f:
        f.write("\n".join(lines) + "\n")
    with replacing(os.path.splitext(path)[0] + ".json") as f:
        json.dump(rows, f, indent=1)
