"""Kernels with compiled functions bound as globals (``femdem.dem.binding``): each binding is its
own function, found again from the disk cache by a new process; a binding that cannot be named
the same in every process is compiled but not cached."""

import os
import subprocess
import sys
import textwrap

import pytest
from numba import njit

from femdem.dem.binding import bind, unbound

g = unbound


@njit(cache=True)
def _plus_one(x):
    return x + 1.0


def _template(x):
    return g(x) + 1.0


def test_bound_copies_keep_apart_and_load_from_the_cache(tmp_path):
    (tmp_path / "laws_here.py").write_text(
        textwrap.dedent("""
        from numba import njit
        from femdem.dem.binding import bind, unbound

        g = unbound

        @njit(cache=True)
        def double(x):
            return 2.0 * x

        @njit(cache=True)
        def square(x):
            return x * x

        def template(x):
            return g(x) + 1.0
        """)
    )
    script = textwrap.dedent("""
        import laws_here as L
        from femdem.dem.binding import bind
        a, b = bind(L.template, "serial", g=L.double), bind(L.template, "serial", g=L.square)
        values = a(3.0), b(3.0)   # (compiled, or loaded from the cache, at the first call)
        print(*values, *[f.stats.cache_hits[f.signatures[0]] for f in (a, b)])
        """)
    runs = [
        subprocess.run(
            [sys.executable, "-c", script],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=300,
            env={**os.environ, "PYTHONPATH": str(tmp_path)},
        )
        for _ in range(2)
    ]
    for res in runs:
        assert res.returncode == 0, res.stderr[-2000:]
    first, second = (res.stdout.split() for res in runs)
    assert first == ["7.0", "10.0", "0", "0"]  # compiled, and written to the cache
    assert second == ["7.0", "10.0", "1", "1"]  # each read back from its own file


def test_a_function_made_inside_another_is_bound_but_not_cached():
    def make(c):
        @njit
        def shift(x):
            return x + c

        return shift

    one, two = bind(_template, "serial", g=make(1.0)), bind(_template, "serial", g=make(2.0))
    assert (one(0.0), two(0.0)) == (2.0, 3.0)
    assert type(one._cache).__name__ == "NullCache"
    cached = bind(_template, "serial", g=_plus_one)
    assert cached(1.0) == 3.0 and type(cached._cache).__name__ != "NullCache"


def test_an_unknown_kind_is_refused_by_name():
    with pytest.raises(ValueError, match="'kind'"):
        bind(_template, "gpu", g=_plus_one)
