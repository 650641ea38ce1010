"""Every kernel of the public tier documents every argument, with its shape and dtype.

In the manner of python-control's docstring test: the numpydoc ``Parameters``
section must name each argument of the signature (``a, b : ...`` lines count
for both), each entry must say what it is made of (a dtype, or a scalar type),
and a kernel that returns something has a ``Returns`` section.
"""
from __future__ import annotations

import ast
import inspect
import re
import textwrap

import pytest

import rtcldl.kernels as K
from rtcldl.kernels import internal

TYPES = re.compile(r"\b(float64|int64|float|int|bool)\b")
PUBLIC = [n for n in K.__all__ if n != "kernel" and (hasattr(getattr(K, n), "py_func")
                                                     or inspect.isfunction(getattr(K, n)))]


def _py(fn):
    return getattr(fn, "py_func", fn)


def _sections(doc: str) -> dict[str, list[str]]:
    lines = inspect.cleandoc(doc).splitlines()
    out, name = {}, None
    for i, line in enumerate(lines):
        if i + 1 < len(lines) and re.fullmatch(r"-{3,}", lines[i + 1].strip()):
            name = line.strip()
            out[name] = []
        elif name and not re.fullmatch(r"-{3,}", line.strip()):
            out[name].append(line)
    return out


def _returns_value(fn) -> bool:
    src = textwrap.dedent(inspect.getsource(_py(fn)))
    tree = ast.parse(src)
    return any(isinstance(node, ast.Return) and node.value is not None
               and not (isinstance(node.value, ast.Constant) and node.value.value is None)
               for node in ast.walk(tree.body[0]))


def test_the_public_tier_is_large_enough_to_mean_something():
    assert len(PUBLIC) >= 25
    assert {"learner_tick", "network_forward", "dense_forward", "bank_step"} <= set(PUBLIC)


def test_internal_tier_is_separate():
    assert not set(internal.__all__) & set(K.__all__)
    for name in internal.__all__:
        assert getattr(internal, name) is getattr(K, name)   # still importable from the old place


@pytest.mark.parametrize("name", PUBLIC)
def test_kernel_docstring_documents_every_argument(name):
    fn = getattr(K, name)
    doc = _py(fn).__doc__
    assert doc, f"{name} has no docstring"
    sec = _sections(doc)
    params = list(inspect.signature(_py(fn)).parameters)
    if params:
        assert "Parameters" in sec, f"{name}: no Parameters section"
        entries = {}
        for line in sec["Parameters"]:
            m = re.match(r"^(\w+(?:\s*,\s*\w+)*)\s*:\s*(.*)$", line)
            if m and not line.startswith(" "):
                for p in re.split(r"\s*,\s*", m.group(1)):
                    entries[p] = m.group(2)
        missing = [p for p in params if p not in entries]
        assert not missing, f"{name}: parameters not documented: {missing}"
        untyped = [p for p in params if not TYPES.search(entries[p])]
        assert not untyped, f"{name}: no shape/dtype given for {untyped}"
        extra = [p for p in entries if p not in params]
        assert not extra, f"{name}: documents parameters it does not have: {extra}"
    if _returns_value(fn):
        assert "Returns" in sec, f"{name}: returns a value but has no Returns section"
        assert TYPES.search(" ".join(sec["Returns"])), f"{name}: Returns gives no type"
