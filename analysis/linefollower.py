"""Checks on the simulated line follower: 2 (T_R), 6 (model fit) and 7 (learning).

The robot drives along ``Track.straight`` (the line is the x axis) with the
kinematic engine and no sensor noise. Small-signal responses are measured
as the difference between a perturbed and an unperturbed run over the same
stretch of track, so that the raster's texture cancels.
"""
from __future__ import annotations

import numpy as np

from .checks import CheckResult, _within
from .linear_loop import forced

START_X = 50.0


def _sim():
    """Import the simulation; None if it is not installed/usable."""
    try:
        from rtcldl.sim import LearnerConfig, SimConfig, Track, World, make_learner, run_trial
    except ImportError as exc:  # pragma: no cover - depends on the environment
        return None, f"rtcldl.sim not usable: {exc}"
    return dict(SimConfig=SimConfig, LearnerConfig=LearnerConfig, Track=Track, World=World,
                run_trial=run_trial, make_learner=make_learner), ""


def _world(sim, cfg, n: int, engine: str = "kinematic"):
    length = START_X + cfg.v0 * cfg.dt * n + 100.0
    w = sim["World"](cfg.replace(noise_std=0.0), track=sim["Track"].straight(length), engine=engine, seed=0)
    w.place(START_X, 0.0, 0.0)
    return w


def drive(sim, cfg, n: int, half_diff=None, action=None, reflex: bool = False, engine: str = "kinematic"):
    """E over ``n`` ticks; wheels ``V0 -/+ u`` with ``u = half_diff + (alpha E if reflex) + beta action``."""
    w = _world(sim, cfg, n, engine)
    e = np.zeros(n)
    e[0] = w.error
    hd = np.zeros(n) if half_diff is None else half_diff
    ac = np.zeros(n) if action is None else action
    for t in range(n):
        u = hd[t] + (cfg.alpha * e[t] if reflex else 0.0) + cfg.beta * ac[t]
        e_next, _ = w.step(cfg.v0 - u, cfg.v0 + u)
        if t + 1 < n:
            e[t + 1] = e_next
    return e


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def _not_run(keys_names, why: str) -> list[CheckResult]:
    return [CheckResult(name=name, equation=eq, measured=None, tolerance=tol, passed=None, key=key,
                        note=f"NOT RUN: {why}") for key, name, eq, tol in keys_names]


# ------------------------------------------------------------------ check 2
def check_T_R_linefollower(n: int = 120, t0: int = 10, amplitudes=(0.003, 0.01, 0.03)):
    """T_R on the line follower: dE from an impulse in A_P vs ``beta * T_R``'s impulse response."""
    sim, why = _sim()
    spec = [("2-linefollower", "2 T_R impulse response, line follower (small signal)",
             "dE/dA_P = beta T_R (linearised about straight driving)", 0.1)]
    if sim is None:
        return _not_run(spec, why), {}
    from rtcldl.zspace import line_follower_loop

    cfg = sim["SimConfig"]()
    model = line_follower_loop(cfg)
    h = np.r_[np.zeros(t0), forced(model.T_R_action, np.eye(1, n - t0).ravel())]
    base = drive(sim, cfg, n, reflex=True)
    rels, fig = [], {}
    for amp in amplitudes:
        pert = drive(sim, cfg, n, action=amp * np.eye(1, n, t0).ravel(), reflex=True)
        de = (pert - base) / amp
        rels.append(_rel(de, h))
        if amp == amplitudes[1]:
            fig = {"dE": de, "h": h, "amp": amp, "dt": cfg.dt}
    worst = max(rels)
    return [CheckResult(
        name=spec[0][1], equation=spec[0][2], measured=worst, tolerance=0.1, passed=_within(worst, 0.1),
        key="2-linefollower",
        note=("||dE/eps - beta T_R impulse|| / ||beta T_R impulse|| for A_P impulses eps = "
              + ", ".join(f"{a:g}: {r:.3g}" for a, r in zip(amplitudes, rels))
              + f"; measured = worst; kinematic engine, reflex alpha={cfg.alpha:g}, beta={cfg.beta:g}, "
                f"dt={cfg.dt:g} s; k_E from {model.k_e_source}"),
    )], fig


# ------------------------------------------------------------------ check 6
def check_linefollower_model(n_open: int = 40, n_closed: int = 300, seed: int = 0):
    """Check 6: the derived Q_R (open loop) and T_R (closed loop) against the simulation."""
    sim, why = _sim()
    specs = [("6-Q_R", "6 line follower Q_R, open-loop small signal", "E = -Q_R x  (x = (V_R - V_L)/2)", 0.1),
             ("6-T_R", "6 line follower T_R, closed-loop small signal", "E = beta T_R A_P", 0.1)]
    if sim is None:
        return _not_run(specs, why), {}
    from rtcldl.zspace import line_follower_loop

    cfg = sim["SimConfig"]()
    model = line_follower_loop(cfg)
    out, fig = [], {"dt": cfg.dt}
    # (a) open loop: a doublet in the half steering difference brings the heading back to 0.
    x = np.zeros(n_open)
    x[0:5], x[5:10] = 0.5, -0.5  # cm/s
    notes = {}
    for engine in ("kinematic", "dynamic"):
        meas = drive(sim, cfg, n_open, half_diff=x, engine=engine) - drive(sim, cfg, n_open, engine=engine)
        pred = -forced(model.q_r, x)
        nrmse = float(np.sqrt(np.mean((meas - pred) ** 2)) / np.sqrt(np.mean(meas ** 2)))
        gain = float(np.dot(meas, pred) / np.dot(pred, pred))  # least-squares scale of the model
        notes[engine] = (nrmse, gain)
        if engine == "kinematic":
            fig["open"] = {"meas": meas, "pred": pred}
    nk, gk = notes["kinematic"]
    nd, gd = notes["dynamic"]
    out.append(CheckResult(
        name=specs[0][1], equation=specs[0][2], measured=nk, tolerance=0.1, passed=_within(nk, 0.1), key="6-Q_R",
        note=(f"NRMSE = RMS(dE_sim - dE_model) / RMS(dE_sim), 0.5 cm/s doublet, {n_open} ticks, kinematic engine; "
              f"least-squares fit of the model's gain: {gk:.4f} (fitted k_E = {gk * model.k_e:.4g}/cm vs derived "
              f"{model.k_e:.4g}/cm); dynamic (pymunk) engine: NRMSE {nd:.3g}, gain {gd:.4f}"),
    ))
    # (b) closed loop with the reflex: a small random +-eps sequence in A_P.
    rng = np.random.default_rng(seed)
    eps = 0.005
    a = eps * np.sign(rng.standard_normal(n_closed))
    meas = drive(sim, cfg, n_closed, action=a, reflex=True) - drive(sim, cfg, n_closed, reflex=True)
    pred = forced(model.T_R_action, a)
    nrmse = float(np.sqrt(np.mean((meas - pred) ** 2)) / np.sqrt(np.mean(meas ** 2)))
    gain = float(np.dot(meas, pred) / np.dot(pred, pred))
    fig["closed"] = {"meas": meas, "pred": pred}
    st = model.loop.stability()
    out.append(CheckResult(
        name=specs[1][1], equation=specs[1][2], measured=nrmse, tolerance=0.1, passed=_within(nrmse, 0.1),
        key="6-T_R",
        note=(f"NRMSE, random +-{eps:g} A_P sequence (seed {seed}), {n_closed} ticks, reflex alpha={cfg.alpha:g}; "
              f"fitted gain {gain:.4f}; derived closed-loop poles |z| = "
              + ", ".join(f"{abs(p):.3f}" for p in st.poles) + f" (stable: {st.stable})"),
    ))
    return out, fig


# ------------------------------------------------------------------ check 7
def _learner(sim, cfg, lc, learning_rate: float, seed: int, error_filter):
    """The simulation's own learner (``rtcldl.sim.make_learner``) with ``error_filter``."""
    return sim["make_learner"](cfg.n_predictors, learning_rate, seed, lc, error_filter=error_filter)


def check_linefollower_learning(tracks=("wavy", "oval", "twisty"), seeds=(0, 1, 2), steps: int = 5000,
                                learning_rate: float = 1e-2):
    """Check 7: T_R filter vs T_R = 1 on the line follower, same seeds, tracks and learning rate."""
    sim, why = _sim()
    specs = [("7-paper", "7 line follower learning, T_R = 1", "dw ~ E x Lambda", None),
             ("7-filter", "7 line follower learning, T_R filter", "dw ~ (F*E) x Lambda,  F = -T_R / |T_R(1)|", None)]
    if sim is None:
        return _not_run(specs, why), {}
    from rtcldl.zspace import design_error_filter, line_follower_loop

    cfg, lc = sim["SimConfig"](), sim["LearnerConfig"]()
    filt = design_error_filter(line_follower_loop(cfg).loop)
    res = {"T_R=1": [], "T_R filter": []}
    for track in tracks:
        reflex = sim["run_trial"](sim["World"](cfg, track=track, seed=0), None, steps)
        ref_abs = float(np.mean(np.abs(reflex.error)))
        for seed in seeds:
            for rule, ef in (("T_R=1", None), ("T_R filter", filt.sos)):
                world = sim["World"](cfg, track=track, seed=seed)
                r = sim["run_trial"](world, _learner(sim, cfg, lc, learning_rate, seed, ef), steps)
                res[rule].append({"track": track, "seed": seed, "rms": r.rms_error, "reflex_rms": reflex.rms_error,
                                  "success": r.success_step(ref_abs), "lost": r.lost_line, "diverged": r.diverged,
                                  "steps": r.steps_run})
    out = []
    summary = {}
    for (key, name, eq, _), rule in zip(specs, ("T_R=1", "T_R filter")):
        rows = res[rule]
        rms = float(np.mean([r["rms"] for r in rows]))
        succ = [r["success"] for r in rows if r["success"] is not None]
        fails = sum(r["lost"] or r["diverged"] for r in rows)
        summary[rule] = (rms, len(succ), float(np.median(succ)) if succ else None)
        out.append(CheckResult(
            name=name, equation=eq, measured=rms, tolerance=None, passed=None, key=key,
            note=(f"mean RMS(E) over {len(rows)} trials ({len(tracks)} tracks x seeds {list(seeds)}, {steps} steps, "
                  f"eta={learning_rate:g}, the simulation's LearnerConfig); reflex-only mean RMS "
                  f"{np.mean([r['reflex_rms'] for r in rows]):.4g}; success in {len(succ)}/{len(rows)} trials, "
                  f"median success step {summary[rule][2]}; lost line or diverged: {fails}"),
        ))
    (r1, s1, m1), (r2, s2, m2) = summary["T_R=1"], summary["T_R filter"]
    winner = "T_R = 1" if r1 < r2 else "the T_R filter"
    # Paired by (track, seed): same world, same initial weights, only the error filter differs.
    diff = np.array([b["rms"] - a["rms"] for a, b in zip(res["T_R=1"], res["T_R filter"])])
    wins = int(np.sum(diff < 0))
    out[1].note += (f". Comparison: lower mean RMS with {winner} ({r1:.4g} vs {r2:.4g}, paired difference "
                    f"filter - T_R=1 = {diff.mean():+.2g} +- {diff.std(ddof=1) if diff.size > 1 else 0.0:.2g} "
                    f"(mean +- sd), filter lower in {wins}/{diff.size} pairs); successes {s1} vs {s2}; "
                    f"median success step {m1} vs {m2} (T_R = 1 vs filter)")
    return out, {"trials": res}
