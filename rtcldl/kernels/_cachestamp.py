"""Keep numba's on-disk kernel cache consistent across edits of the kernel files.

``cache=True`` keys each kernel's cached machine code on the mtime and size of
*its own* source file, but a kernel's code also contains the kernels it calls
from the other files of this package (numba links them in).  After an edit of
``network.py`` (a ``git pull`` in an editable install, say) the cached
``learner_tick`` would silently keep the old network code.  So the package
keeps a stamp of all its kernel sources beside the cache and, when the stamp
changes, deletes this package's cache files so everything recompiles once.
"""
from __future__ import annotations

from pathlib import Path

_STAMP = "rtcldl-kernels.stamp"


def _stamp(src_dir: Path, extra: str = "") -> str:
    lines = [extra] if extra else []
    for p in sorted(src_dir.glob("*.py")):
        st = p.stat()
        lines.append(f"{p.name} {st.st_mtime_ns} {st.st_size}")
    return "\n".join(lines)


def stamp(src_dir: Path, extra: str = "") -> str:
    """The stamp of the sources in ``src_dir`` (and ``extra``): an ``extra`` for the
    :func:`refresh` of another package whose kernels call these."""
    return _stamp(src_dir, extra)


def refresh(src_dir: Path, cache_dir: str | Path | None, extra: str = "") -> bool:
    """Drop stale cache files of the kernels in ``src_dir``; True if it dropped any.

    ``extra`` is part of the stamp too: a compile-time switch (the intrinsics in
    use) that changes what the cached code contains.

    Best effort: an unreadable or read-only cache directory is left alone (numba
    then falls back to compiling, which is always correct for files it tracks).
    """
    if cache_dir is None:
        return False
    cache_dir = Path(cache_dir)
    try:
        current = _stamp(src_dir, extra)
        stamp_file = cache_dir / _STAMP
        if stamp_file.exists() and stamp_file.read_text() == current:
            return False
        modules = {p.stem for p in src_dir.glob("*.py")}
        dropped = False
        if cache_dir.is_dir():
            for f in cache_dir.iterdir():
                if f.suffix in (".nbi", ".nbc") and f.name.split(".", 1)[0] in modules:
                    f.unlink()
                    dropped = True
        cache_dir.mkdir(parents=True, exist_ok=True)
        stamp_file.write_text(current)
        return dropped
    except OSError:
        return False
