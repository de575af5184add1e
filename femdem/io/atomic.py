"""Files written whole or not at all: a temporary file beside the target, flushed to disk and
renamed over it, so a reader (another run sharing a cache, a resumed run) never sees half a file."""

import os


def write_atomically(path, write, binary=True):
    """Call ``write(fh)`` on a temporary file beside ``path``, then rename it to ``path``.
    The folder is made if missing. Returns the file's size, bytes."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    tmp = os.path.join(folder, f".{os.path.basename(path)}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb" if binary else "w") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return os.path.getsize(path)
