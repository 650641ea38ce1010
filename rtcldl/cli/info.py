"""``rtcldl info``: versions, numba cache location and whether kernels are compiled and cached."""
from __future__ import annotations

import argparse
import json
import platform
import sys
from importlib import metadata
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="print versions and the state of the numba kernel cache")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--warm", action="store_true",
                   help="compile the tick and batch kernels now (filling the cache) before reporting")
    p.set_defaults(func=run)


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def kernel_cache_report() -> dict:
    """Per public kernel: whether it is compiled in this process and whether a cache
    index for it exists on disk (so a new process loads instead of compiling)."""
    from numba.core.registry import CPUDispatcher

    import rtcldl.kernels as k

    kernels = {}
    cache_dir = None
    for name in k.__all__:
        obj = getattr(k, name)
        if not isinstance(obj, CPUDispatcher):
            continue
        cached = 0
        try:  # numba's cache internals: best effort, reported as 0 if they move
            cache = obj._cache
            cache_dir = cache_dir or cache._cache_path
            if Path(cache._cache_file._index_path).exists():
                cached = len(cache._cache_file._load_index())
        except Exception:
            pass
        kernels[name] = {"compiled_signatures": len(obj.signatures), "cached_signatures": cached}
    return {"cache_dir": cache_dir, "kernels": kernels}


def warm_kernels() -> None:
    """Run one tick and one batch of a tiny learner so the common kernels get compiled and cached."""
    import numpy as np

    import rtcldl

    for vec in (False, True):
        bank = rtcldl.FilterBank(2, 2, 3, 10)
        net = rtcldl.Network(bank.n_outputs, [3, 2], seed=0)
        learner = rtcldl.ClosedLoopLearner(bank, net)
        x = np.zeros(2)
        learner.step(x, np.zeros(2) if vec else 0.0)
        learner.run(np.zeros((2, 2)), np.zeros((2, 2)) if vec else np.zeros(2))


def run(args: argparse.Namespace) -> int:
    import numba

    import rtcldl

    if args.warm:
        warm_kernels()
    report = {
        "rtcldl": rtcldl.__version__,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "versions": {d: _version(d) for d in ("numpy", "scipy", "numba", "llvmlite", "control",
                                              "pymunk", "opencv-python-headless", "matplotlib",
                                              "pyserial", "tqdm")},
        "numba_disable_jit": bool(numba.config.DISABLE_JIT),
        "numba_cache_dir_env": numba.config.CACHE_DIR or None,
    }
    report.update(kernel_cache_report())
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"rtcldl {report['rtcldl']} on Python {report['python']} ({report['platform']})")
    for dist, ver in report["versions"].items():
        print(f"  {dist:24s} {ver or 'not installed'}")
    print(f"numba cache directory: {report['cache_dir']}")
    if report["numba_disable_jit"]:
        print("NUMBA_DISABLE_JIT is set: kernels run as plain Python")
    ks = report["kernels"]
    n_cached = sum(v["cached_signatures"] > 0 for v in ks.values())
    n_compiled = sum(v["compiled_signatures"] > 0 for v in ks.values())
    print(f"kernels: {len(ks)} public, {n_cached} with a cache index on disk, "
          f"{n_compiled} compiled in this process")
    missing = [n for n, v in ks.items() if not v["cached_signatures"]]
    if missing:
        print("  not cached yet (compiled on first use): " + ", ".join(missing))
    return 0
