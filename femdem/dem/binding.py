"""Kernels specialised on other compiled functions and cached on disk.

A kernel that calls a contact law's function cannot take it as an argument and still be
cached by Numba: the cache index pickles the function type, whose identity is new in every
process, so nothing is ever found again (and two laws in one index can break a later save).
Every process then compiles the stepping anew: some 25 to 40 s for the bonded law on the
machines seen so far, paid by every case that starts.

``bind(template, kind, **functions)`` instead compiles a copy of the Python function
``template`` whose global names are bound to the given compiled functions, under a name of its
own made from what is bound and a hash of the sources it may inline (the ``femdem.dem`` package
and the bound functions' files). Numba's cache then keeps one file per binding, found again by
the next process, and any edit of those sources gives a new name rather than stale code.
"""

import functools
import hashlib
import inspect
import os
import types

from numba import njit

# kinds of copy: threaded (prange runs on the thread pool), serial (prange as range, with
# reference counting), serial without it (a kernel that allocates nothing: cheaper calls),
# and a helper inlined where it is called (a dispatcher over other functions)
KINDS = {
    "threaded": dict(parallel=True),
    "serial": dict(),
    "serial_nrt_off": dict(_nrt=False),
    "inline": dict(inline="always"),
}
_PACKAGE = os.path.dirname(os.path.abspath(__file__))


def unbound(*args):
    """Stands for a name a template leaves to ``bind``; calling it unbound is an error."""
    raise RuntimeError(
        "a kernel template was called without its functions bound (femdem.dem.binding.bind)"
    )


@functools.cache
def _file_hash(path):
    with open(path, "rb") as fh:
        return hashlib.sha1(fh.read()).hexdigest()


@functools.cache
def _package_hash():
    h = hashlib.sha1()
    for folder, dirs, files in sorted(os.walk(_PACKAGE)):
        dirs.sort()
        for name in sorted(files):
            if name.endswith(".py"):
                h.update(name.encode())
                h.update(_file_hash(os.path.join(folder, name)).encode())
    return h.hexdigest()


def _identity(fn):
    """A name for a compiled or plain function that is the same in every process, or None
    (a function made inside another: two of them can share a name)."""
    py = getattr(fn, "py_func", fn)
    name = f"{py.__module__}.{py.__qualname__}"
    if "<locals>" in name or py.__module__ == "__main__":
        return None
    return f"{name}@{_file_hash(inspect.getfile(py))}"


@functools.cache
def _bind(template, kind, functions):
    py = getattr(template, "py_func", template)
    names = [_identity(py)] + [_identity(f) for _, f in functions]
    cache = None not in names
    globs = dict(py.__globals__)
    globs.update(functions)
    fn = types.FunctionType(py.__code__, globs, py.__name__, py.__defaults__, py.__closure__)
    fn.__doc__ = py.__doc__
    fn.__module__ = py.__module__
    if cache:
        key = repr(
            (kind, [(k, n) for (k, _), n in zip(functions, names[1:])], names[0], _package_hash())
        )
        # the qualified name picks Numba's cache file: one per binding and source state
        fn.__qualname__ = f"{py.__name__}__{kind}_{hashlib.sha1(key.encode()).hexdigest()[:16]}"
    return njit(cache=cache, **KINDS[kind])(fn)


def bind(template, kind="threaded", **functions):
    """The compiled copy of ``template`` (a Python function, or a Numba one's ``py_func`` is
    used) of ``kind`` (a key of ``KINDS``) with the global names in ``functions`` bound to
    those (compiled) functions; cached on disk unless something bound was made inside another
    function. Built once per process and binding."""
    if kind not in KINDS:
        raise ValueError(f"bind: 'kind' must be one of {sorted(KINDS)}, got {kind!r}")
    return _bind(template, kind, tuple(sorted(functions.items())))


def serial(kernel, nrt=False):
    """A one-thread copy of a threaded kernel (its prange loops run as range), without
    reference counting unless it allocates (``nrt``): on small scenes the thread pool and
    the counting cost more than the contact arithmetic on every call."""
    return bind(kernel, "serial" if nrt else "serial_nrt_off")
