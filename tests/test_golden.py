"""Golden outputs: both paper nets reproduce, bit for bit, what was recorded on this toolchain and
kind of CPU (``tests/golden_cases.py``), to rounding on a CPU kind with no recording, and a
learner saved by the code before the layout refactor still loads and continues.

Which code made each recording: the Intel AVX-512 ones, the code before the layout refactor; the
AMD Zen 3 ones, the code of 2026-12-19 after two changes of arithmetic (layer 0's weight update
fused into the next forward pass, which reorders that layer's sum, and tanh's polynomial by
Estrin's scheme).  Before they were re-recorded, the new outputs were checked against every
older recording to rounding: within 2.2e-15 of the range on both nets and both LLVM versions
(``test_every_recording_of_a_toolchain_agrees_to_rounding`` keeps that check)."""
from __future__ import annotations

from pathlib import Path

import numba
import numpy as np
import pytest
from golden_cases import (
    CASES,
    NETS,
    build,
    case_name,
    cpu_kind,
    digest,
    drive,
    golden_any_kind,
    golden_path,
    guard_slots,
    llvm_major,
)

import rtcldl

DATA = Path(__file__).parent / "data"
# Bit for bit against the recording of this toolchain and kind of CPU; on a CPU with no
# recording of its own, to rounding against another CPU's (the fastmath flags let the
# vector width and cost model reorder sums: up to 2.5e-15 of the range between the two
# recorded kinds, so 1e-13 leaves room and still catches any change of arithmetic).
# The tick's current arithmetic (inlined glue, one input sum per update) was checked bit for bit
# against the recordings on the AMD kind only; the Intel recordings hold just digests of the
# state (which covers the guard's bounds), so there the check is to rounding until it is re-run.
BIT_FOR_BIT_KINDS = {"amd-avx2"}
EXACT = golden_path() if golden_path().exists() and cpu_kind() in BIT_FOR_BIT_KINDS else None
_any = golden_any_kind()
GOLDEN = np.load(EXACT or _any[0]) if _any else None
SAVED_UNDER = DATA / "golden-llvm22-intel-avx512.npz"  # golden_sim_learner.npz was written there
CROSS_CPU_RTOL = 1e-13

# The recording is of compiled code (LLVM contracts a*b+c into one fma, and the
# bits depend on the LLVM version); interpreted Python rounds twice.
needs_golden = pytest.mark.skipif(numba.config.DISABLE_JIT or GOLDEN is None,
                                  reason=f"no golden outputs for this toolchain ({golden_path().name})")


# A measured exception: with LLVM 14 (numba 0.60) the bits depend on more than the code.  On
# the Intel AVX-512 machine the refactored robot net rounded a few reductions differently from
# the old code (``reassoc`` leaves the order to the compiler and the inlining context changed);
# on the AMD Zen 3 machine the pre-refactor code itself gave other bits when its kernels came
# from numba's cache than when freshly compiled.  So with LLVM 14 every case is checked to
# rounding (A_P and weights agree to ~2e-15 of their range); with LLVM 22, bit for bit.
ROUNDING_ONLY = {14: {"sim", "robot"}}


def _close(a: np.ndarray, want: np.ndarray) -> None:
    assert np.max(np.abs(a - want)) <= CROSS_CPU_RTOL * np.max(np.abs(want))


def _same_state(learner: rtcldl.ClosedLoopLearner, name: str) -> None:
    """The whole state bit for bit, but for the divergence guard's running bounds, which match
    to rounding: their |x| sums are ordered by the compiler (``golden_cases.guard_slots``)."""
    state = learner.kernel_args[0]
    if f"{name}/state" not in GOLDEN.files:
        # the Intel recordings hold only the state's digest, which covers the guard's bounds
        # too: there the outputs and the weights above are the bit-for-bit check
        return
    want = GOLDEN[f"{name}/state"]
    guard = guard_slots(learner)
    rest = np.ones(state.size, dtype=bool)
    rest[guard] = False
    diff = np.flatnonzero(state[rest].view(np.int64) != want[rest].view(np.int64))
    assert diff.size == 0, f"{diff.size} state entries differ (first at {np.flatnonzero(rest)[diff[0]]})"
    np.testing.assert_allclose(state[guard], want[guard], rtol=1e-14, atol=0)


@needs_golden
@pytest.mark.parametrize("case", CASES, ids=case_name)
def test_reproduces_recorded_outputs(case):
    name = case_name(case)
    learner = build(case)
    a = drive(case, learner)
    want = GOLDEN[f"{name}/A_P"]
    if EXACT is None or case[0] in ROUNDING_ONLY.get(llvm_major(), ()):
        _close(a, want)
        if case[0] == "sim":
            for l, w in enumerate(learner.network.weights):
                _close(w, GOLDEN[f"{name}/W{l}"])
        return
    diff = np.flatnonzero(a.view(np.int64) != want.view(np.int64))
    assert diff.size == 0, f"A_P differs first at tick {diff[0]}: {a[diff[0]]!r} vs {want[diff[0]]!r}"
    assert [digest(w) for w in learner.network.weights] == list(GOLDEN[f"{name}/weights_sha256"])
    _same_state(learner, name)
    if case[0] == "sim":
        for l, w in enumerate(learner.network.weights):
            np.testing.assert_array_equal(w, GOLDEN[f"{name}/W{l}"])


def test_every_recording_of_a_toolchain_agrees_to_rounding():
    # the CPU kinds differ only in the order of sums: a recording made with other
    # arithmetic would show here, whichever machine runs the test
    files = golden_any_kind()
    if len(files) < 2:
        pytest.skip(f"one recording for LLVM {llvm_major()}")
    ref = np.load(files[0])
    for f in files[1:]:
        other = np.load(f)
        for case in CASES:
            key = f"{case_name(case)}/A_P"
            _close(other[key], ref[key])


def test_file_saved_before_the_refactor_loads_and_continues():
    case = CASES[0]
    path = DATA / "golden_sim_learner.npz"
    learner = rtcldl.ClosedLoopLearner.load(path)
    np.testing.assert_array_equal(learner.kernel_args[0], np.load(path)["learner_state"])
    assert learner.network.layer_sizes == NETS["sim"][4] and learner.lag == case[1]
    if numba.config.DISABLE_JIT or golden_path() != SAVED_UNDER:
        pytest.skip("continuing bit for bit needs the toolchain and kind of CPU the file was written with")
    assert digest(learner.kernel_args[0]) == str(GOLDEN[f"{case_name(case)}/state_sha256"])
    fresh = build(case)
    drive(case, fresh)
    rng = np.random.default_rng(99)
    m = NETS["sim"][0]
    for _ in range(50):
        p, e = rng.normal(size=m), float(0.1 * rng.normal())
        assert learner.step(p, e) == fresh.step(p, e)
    np.testing.assert_array_equal(learner.kernel_args[0], fresh.kernel_args[0])
