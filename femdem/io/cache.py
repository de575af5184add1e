"""Where femdem keeps what it makes once and reuses: generated samples, calibrations and
meshes, under ``$FEMDEM_CACHE`` (default ``results``, relative to the working folder).

The test suite points FEMDEM_CACHE at a temporary folder, so tests never write into the
checkout's results/ and do not depend on what an earlier run left there."""

import os


def cache_folder(kind):
    """The folder of one kind of cached file ("samples", "meshes"), read when called."""
    return os.path.join(os.environ.get("FEMDEM_CACHE") or "results", kind)


class _Samples:
    """The default ``cache_dir`` of the sample-making functions: the samples folder, read when
    used (so a FEMDEM_CACHE set after import still counts)."""

    def __repr__(self):
        return "cache_folder('samples')"


SAMPLES = _Samples()


def samples_dir(cache_dir):
    """``cache_dir`` itself, or the samples folder where it is the default ``SAMPLES``."""
    return cache_folder("samples") if cache_dir is SAMPLES else cache_dir
