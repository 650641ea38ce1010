"""The reading path of one tick stays short: ``ClosedLoopLearner.step`` reaches the arithmetic
through at most four files, plus the leaves a reader takes on their contract: the fenced
``layout.py``, ``_intrinsics.py``, ``_unbox.py``, ``_jit.py``, the activations (``activations.py``: ``f``
and ``f'``, calling nothing but the fenced ``tanh_``) and the biquad recursions
(``biquads.py``: scipy's ``sosfilt`` recursion, tested against it, calling nothing).

The call graph is walked from the source: every name a function calls is looked up in that
function's own globals, so the walk follows what actually runs (including the variant that
``RTCLDL_SIMD`` selected) and every branch (the rare divergence path and the error filter too).
Run as a script to print the functions and files::

    python tests/test_reading_path.py
"""
from __future__ import annotations

import ast
import inspect
import textwrap
from pathlib import Path

FENCED = {"layout.py", "_intrinsics.py", "_unbox.py", "_jit.py", "activations.py", "biquads.py"}


def _target(obj):
    """``(python function, is_leaf)`` behind ``obj``: a numba dispatcher, an intrinsic (a leaf:
    its body is code generation, not arithmetic to follow) or a plain function."""
    if hasattr(obj, "py_func"):
        return obj.py_func, False
    if hasattr(obj, "_defn"):          # numba.extending.intrinsic
        return obj._defn, True
    return (obj, False) if inspect.isfunction(obj) else (None, True)


def walk(fn, seen=None):
    """Every rtcldl function reachable from ``fn`` by direct calls, as ``{(file, name)}``."""
    import rtcldl

    root = Path(rtcldl.__file__).parent
    seen = {} if seen is None else seen
    fn, leaf = _target(fn)
    if fn is None or fn in seen:
        return seen
    path = Path(inspect.getsourcefile(fn)).resolve()
    if root not in path.parents:
        return seen
    seen[fn] = (path.relative_to(root.parent).as_posix(), fn.__qualname__)
    if leaf:
        return seen
    body = ast.parse(textwrap.dedent(inspect.getsource(fn))).body[0].body  # not the decorators
    for node in (n for stmt in body for n in ast.walk(stmt)):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            obj = fn.__globals__.get(node.func.id)
            if obj is not None:
                walk(obj, seen)
    return seen


def tick_path():
    """The functions one scalar-error ``step`` reaches, from ``ClosedLoopLearner.step`` down.

    ``step`` itself is listed, and the walk starts at the kernel it calls: its other calls
    convert an input that is not yet a float64 vector (``rtcldl._checks``) or raise."""
    import rtcldl
    from rtcldl import kernels

    seen = {}
    step = rtcldl.ClosedLoopLearner.step
    seen[step] = (Path(inspect.getsourcefile(step)).resolve().relative_to(
        Path(rtcldl.__file__).parent.parent).as_posix(), step.__qualname__)
    walk(kernels.internal.learner_step_borrowed, seen)
    return sorted(seen.values())


def test_one_tick_reads_through_at_most_four_files():
    files = {f for f, _ in tick_path()}
    reading = {f for f in files if Path(f).name not in FENCED}
    assert "rtcldl/learner.py" in reading and "rtcldl/kernels/primitives.py" in reading
    assert len(reading) <= 4, sorted(reading)


def test_the_walk_sees_the_arithmetic_and_the_fenced_leaves():
    names = {n for _, n in tick_path()}
    assert {"learner_step_borrowed", "plain", "learner_tick", "dense_forward", "sos_bank_step",
            "backprop_update_c", "tanh_", "view1d"} <= names


if __name__ == "__main__":
    path = tick_path()
    by_file = {}
    for f, n in path:
        by_file.setdefault(f, []).append(n)
    for f, names in by_file.items():
        tag = " (fenced)" if Path(f).name in FENCED else ""
        print(f"{f}{tag}: {len(names)}: {', '.join(names)}")
    print(f"{len(path)} functions in {len(by_file)} files; "
          f"{sum(Path(f).name not in FENCED for f in by_file)} files outside the fenced leaves")
