"""Section 1: one learner tick (filter bank, learn, forward) on the two paper nets, against peers.

All entries of one net are timed in the same run, interleaved (``_timing``);
each row's ratio is its time over rtcldl's fused tick from Python.
"""
from __future__ import annotations

import sys
from pathlib import Path

from . import fcl_peer, torch_peer
from ._timing import interleaved
from .nets import NETS, NetSpec, make, signals
from .sizes import Sizes
from .table import Table

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from naive import naive_learner_from  # noqa: E402  (the tests' plain-NumPy twin)

WHAT = {
    "step": "`ClosedLoopLearner.step` from Python: two type tests, then the kernel's compiled "
            "entry point (past numba's dispatcher; its wrapper checks x and borrows both arrays) "
            "into the fused tick (learn from E_t, filter bank, forward, A_P = c.y)",
    "batch": "`learner.run(P, E)`: the same ticks with the loop inside numba, per tick",
    "twin": "`tests/naive.py`: the same tick in plain NumPy (array ops per layer)",
    "torch_nograd": "the same tick in torch float64 ops under `no_grad`: hand-written deltas, "
                    "`addr_` update; A_P equal to rtcldl's within {agree}",
    "torch_autograd": "the same tick with autograd: `backward()` of E_t sum(y) through the stored "
                      "pass, `SGD(maximize=True).step()`; A_P equal within {agree}",
    "fcl_off": "FCL 2.2.1 `doStep` + outputs, threads off: filter bank, forward, and FCL's own "
               "rule (forward error propagation)",
    "fcl_threads": "the same, FCL's default threading (worker threads started per layer per step)",
}
LABEL = {"step": "rtcldl fused tick from Python", "batch": "rtcldl batch kernel, per tick",
         "twin": "NumPy twin", "torch_nograd": "PyTorch CPU, hand-written no_grad",
         "torch_autograd": "PyTorch CPU, autograd + SGD", "fcl_off": "FCL 2.2.1, threads off",
         "fcl_threads": "FCL 2.2.1, default threading"}


def _agreement_check(spec: NetSpec, mode: str, ticks: int) -> float:
    """torch vs rtcldl over ``ticks`` ticks where learning visibly moves A_P (errors x100, eta 0.05)."""
    P, E = signals(spec, ticks)

    def factory():
        lrn = make(spec)
        lrn.network.learning_rate = 0.05
        return lrn

    return torch_peer.agreement(factory, P, 100 * E, mode)


def entries(spec: NetSpec, sizes: Sizes) -> tuple[dict, dict, dict]:
    """The timed callables of one net, their tick counts, and the peers' notes (absent, agreement)."""
    T = max(sizes.ticks, 1000)
    P, E = signals(spec, T)
    rows = list(P)  # row views, as a control loop hands them over
    errs = [float(e) for e in E]
    fns, units, notes = {}, {}, {}

    step = make(spec).step

    def run_step(n):
        for t in range(n):
            step(rows[t % T], errs[t % T])

    batch = make(spec)

    def run_batch(n):
        batch.run(P[:n], E[:n])

    twin = naive_learner_from(make(spec))

    def run_twin(n):
        for t in range(n):
            twin.tick(rows[t % T], errs[t % T])

    fns.update(step=run_step, batch=run_batch, twin=run_twin)
    units.update(step=sizes.ticks, batch=sizes.ticks, twin=sizes.slow_ticks)

    why = torch_peer.available()
    for mode in ("nograd", "autograd"):
        key = f"torch_{mode}"
        if why:
            notes[key] = why
            continue
        peer = torch_peer.TorchTick(make(spec), P, E, mode)
        fns[key] = peer.run
        units[key] = sizes.slow_ticks
        notes[key] = {"agreement": _agreement_check(spec, mode, sizes.agree_ticks), "threads": torch_peer.threads()}

    why = fcl_peer.available()
    for key, threads, n in (("fcl_off", False, sizes.slow_ticks),
                            ("fcl_threads", True, sizes.fcl_thread_ticks)):
        if why:
            notes[key] = why
            continue
        fns[key] = fcl_peer.FCLTick(spec, P, E, threads=threads).run
        units[key] = n
    return fns, units, notes


def run(sizes: Sizes, nets: dict[str, NetSpec] | None = None) -> tuple[list[Table], dict]:
    """Time every entry on every net; one table per net, and the figures as a dict."""
    tables, data = [], {}
    for name, spec in (nets or NETS).items():
        fns, units, notes = entries(spec, sizes)
        warm = {k: min(units[k], 20) for k in fns}
        times = interleaved(fns, units, sizes.repeats, warm=warm)
        ref = times["step"].median
        tab = Table(f"Learner tick, {name} net ({spec.label})",
                    ["implementation", "µs per tick", "× rtcldl step", "what it computes"])
        figures = {}
        for key in WHAT:
            if key in times:
                us = times[key].median * 1e6
                note = notes.get(key) or {}
                text = WHAT[key].format(agree=f"{note.get('agreement', float('nan')):.1e}")
                if isinstance(note, dict) and "threads" in note:
                    text += f" (torch's {note['threads']} threads)"
                tab.add(LABEL[key], us, times[key].median / ref, text)
                q1, q3 = times[key].spread
                figures[key] = {"us": us, "ratio_to_step": times[key].median / ref,
                                "quartiles_us": [q1 * 1e6, q3 * 1e6], "ticks": units[key],
                                **({k: v for k, v in note.items()} if isinstance(note, dict) else {})}
            else:
                tab.add(LABEL[key], None, None, notes[key])
                figures[key] = {"absent": notes[key]}
        tab.notes.append(f"Medians of {sizes.repeats} interleaved repeats; "
                         f"{units['step']} ticks per repeat for rtcldl, "
                         f"{units['twin']} for the NumPy twin and torch.")
        tables.append(tab)
        data[name] = {"net": spec.label, "entries": figures}
    return tables, data


def dispatch_profile(sizes: Sizes) -> tuple[Table, dict]:
    """Where a tick from Python goes: an empty numba call, the raw kernel, learning on/off.

    * an empty ``@njit`` kernel with the same four arguments as
      ``learner_tick`` (two arrays, a row view, a float): numba's dispatch and
      unboxing alone;
    * the raw kernel ``rtcldl.kernels.learner_tick`` from Python;
    * ``step`` (the raw kernel plus the wrapper's checks);
    * the batch kernel with learning on and with learning off (filter bank +
      forward only): the learning step's share;
    * the filter bank alone in its batch kernel (``FilterBank.run``).
    """
    from numba import njit

    import rtcldl
    from rtcldl.kernels import FASTMATH

    @njit(fastmath=set(FASTMATH))
    def empty(state, layout, x, e):
        return 0.0

    tab = Table("Where a tick goes (profile)", ["net", "part", "µs per tick"])
    data = {}
    for name, spec in NETS.items():
        T = max(sizes.ticks, 1000)
        P, E = signals(spec, T)
        rows, errs = list(P), [float(e) for e in E]
        lrn = make(spec)
        state, layout = lrn.kernel_args
        tick, step = rtcldl.kernels.learner_tick, make(spec).step
        nolearn = make(spec)
        nolearn.learning = False
        learn = make(spec)
        bank = make(spec).filterbank

        def f_empty(n):
            for t in range(n):
                empty(state, layout, rows[t % T], errs[t % T])

        def f_kernel(n):
            for t in range(n):
                tick(state, layout, rows[t % T], errs[t % T])

        def f_step(n):
            for t in range(n):
                step(rows[t % T], errs[t % T])

        fns = {"empty numba call (4 args) from Python": f_empty,
               "raw kernel learner_tick from Python": f_kernel,
               "ClosedLoopLearner.step": f_step,
               "batch kernel, learning on": lambda n: learn.run(P[:n], E[:n]),
               "batch kernel, learning off (bank + forward)": lambda n: nolearn.run(P[:n], E[:n]),
               "batch filter bank alone (FilterBank.run)": lambda n: bank.run(P[:n])}
        times = interleaved(fns, {k: sizes.ticks for k in fns}, sizes.repeats)
        for k, v in times.items():
            tab.add(name, k, v.median * 1e6)
        data[name] = {k: v.median * 1e6 for k, v in times.items()}
    tab.notes.append(f"Medians of {sizes.repeats} interleaved repeats of {sizes.ticks} ticks.")
    return tab, data
