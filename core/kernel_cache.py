"""Where numba keeps the solver's compiled kernels: one directory for each version of its sources.

numba invalidates a cached kernel only when the source file that defines it changes, not when a
kernel it calls from another file does (numba documentation, "Notes on Caching", Cache
limitations). The rough step's kernel distributive.fb_newton_krylov inlines kernels.fb_fields and
distributive_krylov's band LU: after a change to either, an in-place cache went on running the old
code inside it. So the cache directory is named after a digest of every source file of
tribodyn.core, and a changed file means a fresh compile of all kernels (about a minute, once).

The base directory is $NUMBA_CACHE_DIR if set, else $XDG_CACHE_HOME/tribodyn/numba (~/.cache/...);
the last KEEP versions are kept there."""
from __future__ import annotations

import hashlib
import os
import shutil
import sys
from pathlib import Path

KEEP = 4                                   # cache versions kept in the base directory
BASE_ENV = "TRIBODYN_NUMBA_CACHE_BASE"     # the base, passed on to child processes (sweep workers)
SOURCES = Path(__file__).resolve().parent  # the package whose kernels are cached (tribodyn.core)


def source_digest(root: Path = SOURCES) -> str:
    """16 hex digits of SHA-256 over the relative paths and contents of the *.py files under root."""
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


def cache_base() -> Path:
    """The directory holding one subdirectory per source version."""
    base = os.environ.get(BASE_ENV) or os.environ.get("NUMBA_CACHE_DIR")
    if base:
        return Path(base)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "tribodyn" / "numba"


def configure(root: Path = SOURCES) -> Path:
    """Point numba's cache at base/<digest of root's sources> (before any cached kernel is defined);
    prune the base to the KEEP most recently used versions. Returns the directory."""
    base = cache_base()
    target = base / source_digest(root)
    os.environ[BASE_ENV] = str(base)
    os.environ["NUMBA_CACHE_DIR"] = str(target)
    if "numba" in sys.modules:              # numba read its environment on import
        sys.modules["numba"].config.CACHE_DIR = str(target)
    try:
        target.mkdir(parents=True, exist_ok=True)
        os.utime(target)                    # the version in use is the most recent one
        versions = sorted((d for d in base.iterdir() if d.is_dir()), key=lambda d: d.stat().st_mtime, reverse=True)
        for old in versions[KEEP:]:
            shutil.rmtree(old, ignore_errors=True)   # numba tolerates cache files removed under a running process
    except OSError:
        pass                                # not writable: numba falls back to its own locations
    return target
