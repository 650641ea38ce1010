"""Golden outputs: both paper nets reproduce, bit for bit, what the code recorded before the
layout refactor (``tests/golden_cases.py``), and a learner saved then still loads and continues."""
from __future__ import annotations

from pathlib import Path

import numba
import numpy as np
import pytest

import rtcldl
from golden_cases import CASES, NETS, build, case_name, digest, drive

DATA = Path(__file__).parent / "data"
GOLDEN = np.load(DATA / "golden.npz")

# The recording is of compiled code (LLVM contracts a*b+c into one fma); interpreted
# Python rounds twice, so these outputs are only defined with the JIT on.
pytestmark = pytest.mark.skipif(numba.config.DISABLE_JIT, reason="golden outputs are compiled code's")


@pytest.mark.parametrize("case", CASES, ids=case_name)
def test_reproduces_recorded_outputs(case):
    name = case_name(case)
    learner = build(case)
    a = drive(case, learner)
    want = GOLDEN[f"{name}/A_P"]
    diff = np.flatnonzero(a.view(np.int64) != want.view(np.int64))
    assert diff.size == 0, f"A_P differs first at tick {diff[0]}: {a[diff[0]]!r} vs {want[diff[0]]!r}"
    assert [digest(w) for w in learner.network.weights] == list(GOLDEN[f"{name}/weights_sha256"])
    assert digest(learner.kernel_args[0]) == str(GOLDEN[f"{name}/state_sha256"])
    if case[0] == "sim":
        for l, w in enumerate(learner.network.weights):
            np.testing.assert_array_equal(w, GOLDEN[f"{name}/W{l}"])


def test_file_saved_before_the_refactor_loads_and_continues():
    case = CASES[0]
    learner = rtcldl.ClosedLoopLearner.load(DATA / "golden_sim_learner.npz")
    assert digest(learner.kernel_args[0]) == str(GOLDEN[f"{case_name(case)}/state_sha256"])
    fresh = build(case)
    drive(case, fresh)
    rng = np.random.default_rng(99)
    m = NETS["sim"][0]
    for _ in range(50):
        p, e = rng.normal(size=m), float(0.1 * rng.normal())
        assert learner.step(p, e) == fresh.step(p, e)
    np.testing.assert_array_equal(learner.kernel_args[0], fresh.kernel_args[0])
