"""The paper's simulation study, end to end (``rtcldl reproduce``).

Experiments (each trial a fresh robot, filter bank and network; repeat ``r``
uses world seed ``r`` (sensor noise) and network seed ``r`` unless stated):

``main``      reflex-only and learning at eta = 1e-2 on the default track (Fig. sim A-D),
``sweep``     learning at eta in {1e-5 .. 1e-1} (Fig. box B, C); its eta = 1e-2 trials
              are the ``main`` learning trials,
``seeds``     network seeds 0-4 at eta = 1e-2, each over the same noise seeds (Fig. box A),
``tracks``    reflex and learning at eta = 1e-2 on every built-in track,
``transfer``  learn on one built-in track, then run frozen on another,
``inits``     learning at eta = 1e-2 with other network initialisations (an ablation
              that shows why the default init was chosen).

:func:`run_study` runs a :class:`Plan` on a process pool ("spawn": safe on
every platform) and returns a JSON-friendly dict; :mod:`rtcldl.sim.report`
turns it into verdicts and ``results.md``; :mod:`rtcldl.sim.figures` draws it.
"""
from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from rtcldl.sim.config import LearnerConfig, SimConfig
from rtcldl.sim.metrics import success_step
from rtcldl.sim.track import BUILTIN_TRACKS, DEFAULT_TRACK

__all__ = ["Plan", "full_plan", "quick_plan", "run_study", "trial_specs"]

SWEEP_ETAS = (1e-5, 1e-4, 1e-3, 1e-2, 1e-1)
MAIN_ETA = 1e-2
#: (label, init, per-layer scales; 0 = a zero layer) compared with the default in ``inits``
INIT_VARIANTS: tuple[tuple[str, str, tuple[float, ...]], ...] = (
    ("all-positive U[0, 0.1] (reference-style)", "uniform", (0.1, 0.1, 0.1)),
    ("small hidden U[-0.3, 0.3], zero output", "uniform_symmetric", (0.3, 0.3, 0.0)),
    ("U[-1, 1] hidden, random output U[-0.01, 0.01]", "uniform_symmetric", (1.0, 1.0, 0.01)),
)


@dataclass(frozen=True)
class Plan:
    """Sizes of the study.

    Parameters
    ----------
    steps : int
        Steps per trial.
    repeats : int
        Repeats per condition of ``main``, ``sweep`` and ``tracks``.
    seed_repeats : int
        Noise repeats per network seed in ``seeds``.
    n_seeds : int
        Network seeds 0..n_seeds-1 in ``seeds``.
    transfer_pairs : tuple of (str, str)
        ``(train_track, test_track)`` pairs.
    transfer_repeats : int
        Repeats per pair.
    etas : tuple of float
        The learning-rate sweep.
    """

    steps: int = 10000
    repeats: int = 10
    seed_repeats: int = 10
    n_seeds: int = 5
    transfer_pairs: tuple[tuple[str, str], ...] = tuple(
        (a, b) for a in BUILTIN_TRACKS for b in BUILTIN_TRACKS if a != b)
    transfer_repeats: int = 5
    etas: tuple[float, ...] = SWEEP_ETAS
    init_variants: tuple[tuple[str, str, tuple[float, ...]], ...] = INIT_VARIANTS
    track: str = DEFAULT_TRACK
    tracks: tuple[str, ...] = BUILTIN_TRACKS
    record_every: int = 25
    name: str = "full"


def full_plan() -> Plan:
    """The paper's protocol: 10 repeats per condition, 10000-step trials (500 s, ~30 laps).

    The paper ran "trials of 1000+ steps".  At eta = 1e-3 learning needs up to
    ~7300 steps to meet the success condition, so 5000-step trials ended one
    of fifty eta >= 1e-3 trials before it could; 10000 steps let every trial
    show whether it converges (the full study still takes ~25 s on 2 cores)."""
    return Plan()


def quick_plan() -> Plan:
    """A first look in well under 30 s: 3 repeats of shorter trials."""
    return Plan(steps=3000, repeats=3, seed_repeats=2, transfer_pairs=(("wavy", "twisty"),
                ("twisty", "wavy")), transfer_repeats=1, init_variants=INIT_VARIANTS[:1],
                name="quick")


def trial_specs(plan: Plan) -> list[dict[str, Any]]:
    """Every trial of a plan as a picklable dict (see :func:`_run_spec`)."""
    specs: list[dict[str, Any]] = []

    def add(**kw: Any) -> None:
        kw.setdefault("steps", plan.steps)
        kw.setdefault("record_every", plan.record_every)
        kw.setdefault("keep", ())
        kw["id"] = len(specs)
        specs.append(kw)

    for track in plan.tracks:
        for r in range(plan.repeats):
            keep = ("error", "pose") if (track == plan.track and r == 0) else (
                ("error",) if track == plan.track else ())
            add(exp="reflex", track=track, mode="reflex", eta=0.0, world_seed=r, net_seed=r,
                keep=keep)
    for eta in plan.etas:
        for r in range(plan.repeats):
            keep: tuple[str, ...] = ()
            if eta == MAIN_ETA:
                keep = ("error", "wd", "w0") + (("pose",) if r == 0 else ())
            add(exp="sweep", track=plan.track, mode="learn", eta=eta, world_seed=r, net_seed=r,
                keep=keep)
    for track in plan.tracks:
        if track == plan.track:
            continue  # the sweep's eta = 1e-2 trials
        for r in range(plan.repeats):
            add(exp="tracks", track=track, mode="learn", eta=MAIN_ETA, world_seed=r, net_seed=r)
    for s in range(plan.n_seeds):
        for r in range(plan.seed_repeats):
            add(exp="seeds", track=plan.track, mode="learn", eta=MAIN_ETA, world_seed=100 + r,
                net_seed=s)
    for r in range(plan.seed_repeats):  # reflex references for the seeds' noise seeds
        add(exp="reflex", track=plan.track, mode="reflex", eta=0.0, world_seed=100 + r,
            net_seed=0)
    for train, test in plan.transfer_pairs:
        for r in range(plan.transfer_repeats):
            add(exp="transfer", track=test, train_track=train, mode="frozen", eta=MAIN_ETA,
                world_seed=r, net_seed=r)
    for label, init, scale in plan.init_variants:
        for r in range(plan.repeats):
            add(exp="inits", variant=label, init=init, init_scale=tuple(scale), track=plan.track,
                mode="learn", eta=MAIN_ETA, world_seed=r, net_seed=r)
    return specs


_CACHE: dict[Any, Any] = {}


def _world(track: str, config: SimConfig, seed: int):
    """A World, re-using this process's raster of the track."""
    from rtcldl.sim.track import Track
    from rtcldl.sim.world import World

    key = (track, config)
    if key not in _CACHE:
        tr = Track.resolve(track)
        _CACHE[key] = (tr, tr.rasterise(config))
    tr, raster = _CACHE[key]
    return World(config, track=tr, seed=seed, raster=raster)


def _run_spec(job: tuple[dict[str, Any], SimConfig, LearnerConfig]) -> dict[str, Any]:
    """Run one trial spec (in a worker process); returns a compact, picklable summary."""
    from rtcldl.sim.trial import make_learner, run_trial

    spec, config, lconfig = job
    if "init" in spec:
        lconfig = dataclasses.replace(lconfig, init=spec["init"], init_scale=spec["init_scale"])
    t0 = time.perf_counter()
    out: dict[str, Any] = {k: v for k, v in spec.items() if k != "keep"}
    learner = None
    if spec["mode"] != "reflex":
        learner = make_learner(config.n_predictors, spec["eta"], spec["net_seed"], lconfig)
    if spec["mode"] == "frozen":
        train = run_trial(_world(spec["train_track"], config, spec["world_seed"]), learner,
                          spec["steps"], record_every=spec["steps"])
        out["train_rms"] = train.rms_error
        out["train_lost_line"] = train.lost_line or train.diverged
        learner.learning = False
        learner.reset()
    res = run_trial(_world(spec["track"], config, spec["world_seed"]), learner, spec["steps"],
                    record_every=spec["record_every"])
    out.update(steps_run=res.steps_run, rms=res.rms_error, mean_abs=res.mean_abs_error,
               lost_line=bool(res.lost_line), diverged=bool(res.diverged),
               mean_abs_action=float(np.mean(np.abs(res.action))) if res.steps_run else 0.0)
    keep = spec["keep"]
    if "error" in keep:
        out["error"] = res.error.astype(np.float32)
    if "pose" in keep:
        out["pose"] = res.pose.astype(np.float32)
    if learner is not None and len(res.wd_steps):
        out["wd_final"] = res.weight_distance[-1]
    if "wd" in keep and learner is not None:
        out["wd_steps"] = res.wd_steps
        out["wd"] = res.weight_distance
    if "w0" in keep and learner is not None:
        out["w0"] = res.first_layer
        out["w0_init"] = learner.network.initial_weights[0]
        # the network's small-signal gain from each input to A_P (tanh' = 1 at u = 0)
        gain = np.eye(1)
        for w in reversed(learner.network.weights):
            gain = gain @ w
        out["input_gain"] = gain[0]
    # the success test needs the whole |E| trace; keep its moving average's verdict inputs small
    out["abs_error_trace"] = np.abs(res.error).astype(np.float32)
    out["wall_s"] = time.perf_counter() - t0
    return out


def _warm_up(config: SimConfig, lconfig: LearnerConfig) -> None:
    """Compile (or load) every numba kernel of a trial once in this process, so that the
    workers find a warm on-disk cache instead of each compiling the same kernels."""
    from rtcldl.sim.trial import make_learner, run_trial
    from rtcldl.sim.track import Track
    from rtcldl.sim.world import World

    world = World(config, track=Track.straight(200.0))
    run_trial(world, make_learner(config.n_predictors, 1e-3, 0, lconfig), 3, record_every=1)


def _worker_init() -> None:
    # one BLAS thread per worker: the pool already uses the cores
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def run_study(plan: Plan | None = None, *, jobs: int = 2, config: SimConfig | None = None,
              learner_config: LearnerConfig | None = None,
              progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Run every trial of ``plan`` on ``jobs`` processes and attach the success steps.

    Returns a dict with ``plan``, ``config``, ``learner_config``, ``trials`` (one dict per
    trial, in spec order; arrays kept where the figures need them) and ``wall_time_s``.
    ``progress(done, total)`` is called after each trial.
    """
    plan = plan or full_plan()
    config = config or SimConfig()
    lconfig = learner_config or LearnerConfig()
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be an int >= 1, got {jobs!r}")
    specs = trial_specs(plan)
    work = [(s, config, lconfig) for s in specs]
    # longest first: the frozen transfer trials run two trials each
    order = sorted(range(len(work)), key=lambda i: specs[i]["mode"] != "frozen")
    t0 = time.perf_counter()
    results: list[dict[str, Any] | None] = [None] * len(work)
    done = 0
    if jobs == 1:
        for i in order:
            results[i] = _run_spec(work[i])
            done += 1
            if progress:
                progress(done, len(work))
    else:
        import multiprocessing as mp

        _warm_up(config, lconfig)
        ctx = mp.get_context("spawn")
        with ctx.Pool(jobs, initializer=_worker_init) as pool:
            for res in pool.imap_unordered(_run_spec, [work[i] for i in order], chunksize=1):
                results[res["id"]] = res
                done += 1
                if progress:
                    progress(done, len(work))
    trials = [r for r in results if r is not None]
    _attach_success(trials)
    return {"plan": dataclasses.asdict(plan), "config": config.to_dict(),
            "learner_config": lconfig.to_dict(), "trials": trials,
            "wall_time_s": time.perf_counter() - t0, "jobs": jobs, "sim_config": config}


def _attach_success(trials: list[dict[str, Any]]) -> None:
    """Success step of every trial against the reflex trial of the same track and noise seed."""
    ref = {(t["track"], t["world_seed"]): t for t in trials if t["mode"] == "reflex"}
    for t in trials:
        r = ref.get((t["track"], t["world_seed"]))
        t["reflex_mean_abs"] = r["mean_abs"] if r is not None else None
        t["reflex_rms"] = r["rms"] if r is not None else None
        trace = t.pop("abs_error_trace")
        if r is None or not r["mean_abs"] > 0:
            t["success_step"] = None
            continue
        t["success_step"] = success_step(trace.astype(np.float64), float(r["mean_abs"]))
