"""The cases of the golden-output test (``tests/test_golden.py``).

Each case builds one of the paper's two nets (simulation: 8 x 5 filters ->
[12, 6, 1]; robot: 48 x 5 filters -> 11 hidden layers of 11 -> 3 with
``c = [1, 3, 5]``), feeds it 1000 ticks of seeded random predictors and
errors with learning on, and records ``A_P`` and the final learner state.
``python tests/golden_cases.py`` wrote ``tests/data/golden-llvm<N>-<cpu>.npz``; it
was run once per toolchain (numba 0.68 / LLVM 22 and numba 0.60 / LLVM 14) and
kind of CPU, on the code before the layout refactor (commit 5d0c52a), and must
not be re-run on newer code to make a failing golden test pass.  The bits depend
on the LLVM version and on the CPU numba compiles for: with ``reassoc`` and
``contract`` LLVM may order and fuse sums differently for another vector width
or cost model (an Intel AVX-512 part and an AMD Zen 3 differ by up to 2.5e-15
of A_P's range after 1000 ticks).
"""
from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import numpy as np

import rtcldl

T = 1000
NETS = {
    # name: (channels, filters, min_period, max_period, layers, output weights, eta)
    "sim": (8, 5, 3, 10, [12, 6, 1], [1.0], 0.05),
    "robot": (48, 5, 5, 10, [11] * 11 + [3], [1.0, 3.0, 5.0], 0.02),
}
# (net, lag, propagation, driver, bias, error filter)
CASES = [(net, lag, prop, "step", False, False)
         for net in NETS for lag in (1, 0) for prop in ("backprop", "local")]
CASES += [("robot", 1, "backprop", "run_vec", True, True),
          ("sim", 0, "backprop", "run", True, True)]
EF = ([0.5, 0.3], [1.0, -0.4])


def case_name(case) -> str:
    net, lag, prop, driver, bias, ef = case
    return f"{net}_lag{lag}_{prop}_{driver}" + ("_bias" if bias else "") + ("_ef" if ef else "")


def build(case, pkg=rtcldl) -> rtcldl.ClosedLoopLearner:
    """The learner of ``case``, from the package ``pkg`` (another copy of rtcldl in ``bench/ab_tick.py``)."""
    net, lag, prop, driver, bias, ef = case
    m, k, tmin, tmax, layers, c, eta = NETS[net]
    bank = pkg.FilterBank(m, k, tmin, tmax, q=0.51)
    nw = pkg.Network(bank.n_outputs, layers, activation="tanh", learning_rate=eta, seed=3,
                     init="uniform_symmetric", propagation=prop, bias=bias,
                     bias_learning_rate=eta / 2 if bias else 0.0)
    return pkg.ClosedLoopLearner(bank, nw, output_weights=c, lag=lag,
                                 error_filter=EF if ef else None)


def drive(case, learner) -> np.ndarray:
    net, lag, prop, driver, bias, ef = case
    m, n_out = NETS[net][0], NETS[net][4][-1]
    rng = np.random.default_rng(11)
    P = 0.3 * rng.normal(size=(T, m))
    if driver == "run_vec":
        return learner.run(P, 0.1 * rng.normal(size=(T, n_out)))
    E = 0.1 * rng.normal(size=T)
    if driver == "run":
        return learner.run(P, E)
    return np.array([learner.step(P[t], float(E[t])) for t in range(T)])


def digest(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a, dtype=np.float64).tobytes()).hexdigest()


def cpu_kind() -> str:
    """The kind of CPU a recording holds for: vendor and widest vector unit, e.g. ``amd-avx2``."""
    import platform

    import llvmlite.binding

    vendor = platform.machine()
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        info = ""
    for tag, name in (("GenuineIntel", "intel"), ("AuthenticAMD", "amd")):
        if tag in info:
            vendor = name
    features = llvmlite.binding.get_host_cpu_features()
    width = ("avx512" if features.get("avx512f") else "avx2" if features.get("avx2")
             else llvmlite.binding.get_host_cpu_name())
    return f"{vendor}-{width}"


def llvm_major() -> int:
    import llvmlite.binding

    return llvmlite.binding.llvm_version_info[0]


def golden_path() -> Path:
    """The recording for this toolchain and this machine's kind of CPU."""
    return Path(__file__).parent / "data" / f"golden-llvm{llvm_major()}-{cpu_kind()}.npz"


def golden_any_kind() -> list[Path]:
    """Every recording of this toolchain, whatever CPU it was made on."""
    return sorted((Path(__file__).parent / "data").glob(f"golden-llvm{llvm_major()}-*.npz"))


def guard_slots(learner: rtcldl.ClosedLoopLearner) -> np.ndarray:
    """Indices in the learner's state of the divergence guard's running bounds.

    ``PAR_WBOUND`` (an upper bound of max |W|) and ``PAR_STEP`` (the last step bound) of each
    layer: sums of |x| whose order the fastmath flags leave to the compiler, so they may differ
    in the last bit between builds with different inlining while every weight and output is
    the same bit for bit.  They only decide whether the exact overflow check runs.
    """
    from rtcldl.kernels import layout as L

    state, lay = learner.kernel_args
    lay = np.asarray(lay).astype(np.int64)
    net_off = int(lay[L.LRN_OFF_NET])
    net = lay[int(lay[L.LRN_LOFF_NET]):int(lay[L.LRN_LOFF_NET]) + int(lay[L.LRN_LLEN_NET])]
    slots = []
    for l in range(int(net[L.NET_NLAYERS])):
        rec = net[L.NET_HDR + l * L.LAYER_REC:L.NET_HDR + (l + 1) * L.LAYER_REC]
        par = net_off + int(rec[L.LAY_OFF_PAR])
        slots += [par + L.PAR_WBOUND, par + L.PAR_STEP]
    return np.array(slots, dtype=np.int64)


def record(path: Path) -> None:
    arrays = {}
    for case in CASES:
        name = case_name(case)
        learner = build(case)
        arrays[f"{name}/A_P"] = drive(case, learner)
        arrays[f"{name}/state_sha256"] = np.array(digest(learner.kernel_args[0]))
        arrays[f"{name}/state"] = learner.kernel_args[0].copy()
        arrays[f"{name}/weights_sha256"] = np.array(
            [digest(w) for w in learner.network.weights])
        if case[0] == "sim":
            for l, w in enumerate(learner.network.weights):
                arrays[f"{name}/W{l}"] = w
        saved = path.parent / "golden_sim_learner.npz"
        if case == CASES[0] and not saved.exists():  # a fixture of the old code: never rewritten
            learner.save(saved)
    np.savez_compressed(path, **arrays)


if __name__ == "__main__":
    record(Path(sys.argv[1]) if len(sys.argv) > 1 else golden_path())
