"""Versioned, atomically written ``.npz`` files for saved objects."""
from __future__ import annotations

import json
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

FORMAT_VERSION = 1


def save_npz(path: str | os.PathLike, kind: str, config: dict, arrays: dict[str, np.ndarray]) -> Path:
    """Write ``arrays`` plus a JSON header to ``path`` via a temporary file and a rename,
    so a crash mid-write never leaves a truncated file under the final name."""
    path = Path(path)
    header = json.dumps({"format": "rtcldl", "kind": kind, "version": FORMAT_VERSION,
                         "config": config})
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, __header__=np.array(header), **arrays)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def load_npz(path: str | os.PathLike, kind: str) -> tuple[dict, dict[str, np.ndarray]]:
    """Read a file written by ``save_npz``; raise ``ValueError`` for anything else."""
    path = Path(path)
    try:
        data = np.load(path, allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):  # a plain .npy holds one array
            raise ValueError("not an .npz archive")
        with data:
            arrays = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as exc:
        raise ValueError(f"{path}: not a readable rtcldl file (truncated or corrupt?): {exc}") from None
    if "__header__" not in arrays:
        raise ValueError(f"{path}: not an rtcldl file (no header)")
    try:
        header: dict[str, Any] = json.loads(str(arrays.pop("__header__")))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: corrupt rtcldl header: {exc}") from None
    if not isinstance(header, dict) or header.get("format") != "rtcldl":
        raise ValueError(f"{path}: not an rtcldl file")
    if header.get("kind") != kind:
        raise ValueError(f"{path}: holds a {header.get('kind')!r}, expected a {kind!r}")
    if header.get("version") != FORMAT_VERSION:
        raise ValueError(f"{path}: file format version {header.get('version')} "
                         f"is not supported (this rtcldl reads version {FORMAT_VERSION})")
    config = header.get("config")
    if not isinstance(config, dict):
        raise ValueError(f"{path}: rtcldl header has no configuration")
    return config, arrays


def require(arrays: dict[str, np.ndarray], key: str, shape: tuple, path: Any) -> np.ndarray:
    """Fetch ``key`` with the expected shape and dtype, or explain what is wrong."""
    if key not in arrays:
        raise ValueError(f"{path}: missing array {key!r}")
    arr = arrays[key]
    if arr.shape != tuple(shape) or arr.dtype.kind not in "fi":
        raise ValueError(f"{path}: array {key!r} has shape {arr.shape} dtype {arr.dtype}, "
                         f"expected {tuple(shape)}")
    return arr
