"""The numba kernel cache follows every source file of tribodyn.core (core/kernel_cache.py).

numba alone invalidates a cached kernel only when its own file changes; a kernel calling one from
another file kept the old callee's code. These tests change a callee in a throw-away package and
check that a new process runs the new code, and that the solver's kernels are cached per version."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numba
import pytest

from tribodyn.core import KERNEL_CACHE_DIR, kernel_cache

CALLEE = """
import numba as nb

@nb.njit(cache=True)
def scale(x):
    return {factor} * x
"""
CALLER = """
import numba as nb
from .callee import scale

@nb.njit(cache=True)
def twice_scaled(x):
    return 2.0 * scale(x)
"""
RUN = """
import sys
sys.path.insert(0, {parent!r})
from tribodyn.core import kernel_cache
from pathlib import Path
kernel_cache.configure(Path({pkg!r}))
from kpkg.caller import twice_scaled
print(twice_scaled(1.0))
"""


def _write_package(root: Path, factor: float):
    pkg = root / "kpkg"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "callee.py").write_text(CALLEE.format(factor=factor))
    (pkg / "caller.py").write_text(CALLER)
    return pkg


def _run(root: Path, pkg: Path, base: Path) -> float:
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", kernel_cache.BASE_ENV)}
    env[kernel_cache.BASE_ENV] = str(base)
    out = subprocess.run([sys.executable, "-c", RUN.format(parent=str(root), pkg=str(pkg))], env=env,
                         capture_output=True, text=True, timeout=300, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def test_a_changed_callee_in_another_file_is_recompiled(tmp_path):
    base = tmp_path / "cache"
    pkg = _write_package(tmp_path, 3.0)
    assert _run(tmp_path, pkg, base) == 6.0
    first = base / kernel_cache.source_digest(pkg)
    assert list(first.rglob("*caller.twice_scaled*.nbi")), "the kernel was not cached there"
    assert _run(tmp_path, pkg, base) == 6.0            # from the cache
    (pkg / "callee.py").write_text(CALLEE.format(factor=5.0))
    assert _run(tmp_path, pkg, base) == 10.0           # the caller's file is unchanged
    # (the subprocess's tribodyn.core has its own version directory there too)
    versions = {d.name for d in base.iterdir() if d.is_dir()} - {Path(KERNEL_CACHE_DIR).name}
    assert versions == {first.name, kernel_cache.source_digest(pkg)}


def test_the_digest_follows_contents_and_names_only(tmp_path):
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "b.py").write_text("y = 2\n")
    d0 = kernel_cache.source_digest(tmp_path)
    assert kernel_cache.source_digest(tmp_path) == d0
    os.utime(tmp_path / "a.py", (1.0, 1.0))            # a touched file is the same version
    assert kernel_cache.source_digest(tmp_path) == d0
    (tmp_path / "a.py").write_text("x = 3\n")
    d1 = kernel_cache.source_digest(tmp_path)
    assert d1 != d0
    (tmp_path / "a.py").rename(tmp_path / "c.py")
    assert kernel_cache.source_digest(tmp_path) not in (d0, d1)


def test_configure_keeps_the_most_recent_versions(tmp_path, monkeypatch):
    base = tmp_path / "cache"
    monkeypatch.setenv(kernel_cache.BASE_ENV, str(base))
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(base / "ignored"))
    before = numba.config.CACHE_DIR
    try:
        src = tmp_path / "src"
        src.mkdir()
        made = []
        for v in range(kernel_cache.KEEP + 2):
            (src / "k.py").write_text(f"v = {v}\n")
            made.append(kernel_cache.configure(src))
            os.utime(made[-1], (1e9 + v, 1e9 + v))     # distinct ages, oldest first
        assert made[-1] == base / kernel_cache.source_digest(src)
        assert os.environ["NUMBA_CACHE_DIR"] == numba.config.CACHE_DIR == str(made[-1])
        kept = sorted(d for d in base.iterdir() if d.is_dir())
        # the configure of the last version pruned all but the KEEP newest ones it saw
        assert made[-1] in kept and made[0] not in kept
        assert len(kept) == kernel_cache.KEEP
    finally:
        numba.config.CACHE_DIR = before


def test_the_solvers_kernels_are_cached_under_the_version_directory():
    from tribodyn.core.ehl import distributive, kernels
    assert Path(KERNEL_CACHE_DIR).name == kernel_cache.source_digest()
    for kernel in (distributive.fb_newton_krylov, kernels.fb_fields):
        cache = getattr(kernel, "_cache", None)
        if cache is None or not hasattr(cache, "_cache_path"):
            pytest.fail(f"numba's dispatcher has no _cache._cache_path: check {kernel.__name__}'s cache location "
                        f"by hand for this numba {numba.__version__}")
        assert Path(cache._cache_path).is_relative_to(KERNEL_CACHE_DIR)
