"""``femdem doctor --clear-cache``: Numba's cache files go, nothing else does."""

from femdem.doctor import clear_cache


def test_clear_cache_removes_only_compiled_kernels(tmp_path):
    cache = tmp_path / "dem" / "__pycache__"
    cache.mkdir(parents=True)
    for name, text in (
        ("kernels.pair_forces-80.py312.nbi", "index"),
        ("kernels.pair_forces-80.py312.1.nbc", "code"),
        ("kernels.cpython-312.pyc", "bytecode"),
    ):
        (cache / name).write_text(text)
    (tmp_path / "kernels.py").write_text("source")
    files, size = clear_cache(str(tmp_path))
    assert (files, size) == (2, len("index") + len("code"))
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == [
        "kernels.cpython-312.pyc",
        "kernels.py",
    ]
    assert clear_cache(str(tmp_path)) == (0, 0)
