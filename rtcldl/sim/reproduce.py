"""The paper's simulation study, end to end (``rtcldl reproduce``): planning and running.

Experiments (every trial a fresh robot, filter bank and network):

``grid``      the PID baseline's grid search, on each built-in track (the exact track, start
              at its first point); the best gains by tail RMS among the grid points that
              follow the line become that track's baseline,
``tracks``    on every built-in track, ``repeats`` worlds: repeat 0 is the built-in track
              from its first point, repeat ``r >= 1`` a seeded variant of its shape
              (:meth:`Track.variant`) from a seeded random start; on each world the reflex,
              the best PID and learning at ``MAIN_ETA`` (network seed ``r``),
``sweep``     learning at every eta of the sweep on the main track's worlds,
``seeds``     network seeds 0..n_seeds-1 on the main track's first ``seed_repeats`` worlds,
``inits``     other initialisations (the reference library's among them) on the main track,
``lag``       learning that pairs E_t with the forward pass of t - k (``lag_arms``), on the
              main track's worlds: for a plant with actuation delay (:mod:`rtcldl.sim.pairing`),
``gradient``  the gradient-following learner (``LearnerConfig.loop_response``, e.g. the loop's
              impulse response measured in the world) on every built-in track's worlds; the
              arm ``"measured-pid"`` learns on top of the track's best PID reflex, through
              that loop's measured response (``controller=`` of
              :func:`~rtcldl.sim.loopresponse.measured_loop_response`, l1-normalised: integral
              action makes its DC gain 0),
``transfer``  learn on the main track (the built-in one), freeze, then run on the other
              built-in tracks and on ``n_random`` seeded random tracks never trained on,
              beside the reflex and the main track's best PID there.

Every trial that is compared with the reflex runs on the same world (track, start, noise
seed) as its reflex reference.  :func:`run_study` runs the jobs on local processes or a
Dask cluster (:mod:`rtcldl.sim.executors`) and returns a typed :class:`~rtcldl.sim.records.Study`;
:mod:`rtcldl.sim.claims` judges it, :mod:`rtcldl.sim.report` writes it and
:mod:`rtcldl.sim.figures` draws it.
"""
from __future__ import annotations

import dataclasses
import functools
import itertools
import time
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from rtcldl.sim.config import LearnerConfig, SimConfig
from rtcldl.sim.records import MAIN_ETA, PID_ARM, REFERENCE_INIT, SWEEP_ETAS, Study, TrialRecord, TrialSpec
from rtcldl.sim.track import BUILTIN_TRACKS, DEFAULT_TRACK

__all__ = ["Plan", "full_plan", "quick_plan", "run_study", "plan_jobs", "grid_jobs", "best_pid",
           "follow_distance", "make_track"]

#: (label, init, per-layer scales; 0 = a zero layer) compared with the default in ``inits``
INIT_VARIANTS: tuple[tuple[str, str, tuple[float, ...]], ...] = (
    REFERENCE_INIT,
    ("small hidden U[-0.3, 0.3], zero output", "uniform_symmetric", (0.3, 0.3, 0.0)),
    ("U[-1, 1] hidden, random output U[-0.01, 0.01]", "uniform_symmetric", (1.0, 1.0, 0.01)),
)
#: ``Plan.engine``: the pymunk kinematic world, or the whole-episode kernel (bit for bit the same).
ENGINES = ("kinematic", "njit")
#: The PID grid (``kp``, ``ki`` per s, ``kd`` in s; gains in units of alpha).
PID_GRID = ((0.25, 0.35, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 3.0), (0.0, 3.0, 5.0, 10.0, 20.0, 30.0, 50.0),
            (0.0, 0.02, 0.04, 0.07, 0.1, 0.15))


@dataclass(frozen=True)
class Plan:
    """Sizes of the study (see the module docstring for the experiments)."""

    steps: int = 10000
    repeats: int = 10
    seed_repeats: int = 10
    n_seeds: int = 5
    etas: tuple[float, ...] = SWEEP_ETAS
    init_variants: tuple[tuple[str, str, tuple[float, ...]], ...] = INIT_VARIANTS
    track: str = DEFAULT_TRACK
    tracks: tuple[str, ...] = BUILTIN_TRACKS
    pid_grid: tuple[tuple[float, ...], ...] = PID_GRID
    grid_steps: int = 5000
    transfer_repeats: int = 3
    n_random: int = 10
    transfer_steps: int = 4000
    lag_arms: tuple[int, ...] = (3,)
    gradient_arms: tuple[str, ...] = ("measured", "measured-pid")
    record_every: int = 25
    name: str = "full"
    #: ``"kinematic"`` or ``"njit"`` (see :data:`ENGINES`); the ``lag`` and ``gradient``
    #: arms run on ``"kinematic"`` either way (the njit engine has neither learner).
    engine: str = "kinematic"

    def __post_init__(self) -> None:
        if self.engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, got {self.engine!r}")


def full_plan() -> Plan:
    """The paper's protocol: 10 repeats per condition, 10000-step trials."""
    return Plan()


def quick_plan() -> Plan:
    """A first look in well under a minute: 3 repeats of shorter trials, a small PID grid."""
    return Plan(steps=3000, repeats=3, seed_repeats=2, init_variants=INIT_VARIANTS[:1],
                pid_grid=((0.75, 1.0, 1.5), (0.0, 10.0, 20.0), (0.0, 0.04, 0.07)),
                grid_steps=2000, transfer_repeats=1, n_random=10, transfer_steps=1500,
                lag_arms=(), gradient_arms=(), name="quick")


def follow_distance(config: SimConfig) -> float:
    """A trial "follows the line" when it never loses it and the error sensors' midpoint
    stays within this many cm of the centreline (``error_half_spacing + line_width / 2``:
    the line still under one of the error sensors)."""
    return config.error_half_spacing + 0.5 * config.line_width


def _start(shape: str, r: int) -> float:
    if r == 0:
        return 0.0
    rng = np.random.default_rng([r, sum(map(ord, shape))])
    return float(rng.uniform())


def _world_spec(shape: str, r: int) -> dict:
    return {"shape": shape, "variant": None if r == 0 else r, "start": _start(shape, r),
            "world_seed": r}


def grid_jobs(plan: Plan) -> list[list[TrialSpec]]:
    """The PID grid, one job per built-in track and chunk of grid points."""
    pts = list(itertools.product(*plan.pid_grid))
    jobs = []
    for shape in plan.tracks:
        specs = [TrialSpec(exp="grid", mode="pid", pid=tuple(map(float, g)), steps=plan.grid_steps,
                           engine=plan.engine, **_world_spec(shape, 0)) for g in pts]
        jobs += [specs[i:i + 24] for i in range(0, len(specs), 24)]
    return jobs


def plan_jobs(plan: Plan, pid_gains: dict[str, tuple[float, float, float]]) -> list[list[TrialSpec]]:
    """Every trial after the grid, grouped into jobs; each job's first trial is the reflex
    reference of the world the job's other trials share (a transfer job: of each test world)."""
    jobs: list[list[TrialSpec]] = []
    s = plan.steps
    for shape in plan.tracks:
        for r in range(plan.repeats):
            w = _world_spec(shape, r)
            main = shape == plan.track
            job = [TrialSpec(exp="tracks", mode="reflex", steps=s, keep=("error", "pose") if main and r == 0 else (),
                             **w),
                   TrialSpec(exp="tracks", mode="pid", pid=pid_gains[shape], steps=s,
                             keep=("error", "pose") if main and r == 0 else (), **w),
                   TrialSpec(exp="tracks", mode="learn", eta=MAIN_ETA, net_seed=r, steps=s,
                             keep=(("error", "wd", "w0") + (("pose", "action") if r == 0 else ()))
                             if main else (), **w)]
            if main:
                job += [TrialSpec(exp="sweep", mode="learn", eta=e, net_seed=r, steps=s, **w)
                        for e in plan.etas if e != MAIN_ETA]
                if r < plan.seed_repeats:
                    job += [TrialSpec(exp="seeds", mode="learn", eta=MAIN_ETA, net_seed=n, steps=s, **w)
                            for n in range(plan.n_seeds)]
                job += [TrialSpec(exp="inits", mode="learn", eta=MAIN_ETA, net_seed=r, init=v, steps=s,
                                  keep=("wd",), **w) for v in plan.init_variants]
                job += [TrialSpec(exp="lag", mode="learn", eta=MAIN_ETA, net_seed=r, lag=k, steps=s, **w)
                        for k in plan.lag_arms]
            job += [TrialSpec(exp="gradient", mode="learn", eta=MAIN_ETA, net_seed=r, loop_response=g,
                              pid=pid_gains[shape] if g == PID_ARM else None, steps=s, **w)
                    for g in plan.gradient_arms]
            jobs.append(job)
    tests = [(t, None) for t in plan.tracks if t != plan.track] + [("random", k) for k in range(plan.n_random)]
    for r in range(plan.transfer_repeats):
        for shape, k in tests:  # one job per test world (each trains its own copy: same seed, same net)
            w = {"shape": shape, "variant": k, "start": 0.0, "world_seed": r}
            # the paper's rule, then each gradient arm (the PID arm trains and runs on the
            # main track's best PID, the same PID the job runs alone)
            jobs.append([TrialSpec(exp="transfer", mode="reflex", steps=plan.transfer_steps, **w),
                         TrialSpec(exp="transfer", mode="pid", pid=pid_gains[plan.track],
                                   steps=plan.transfer_steps, **w)]
                        + [TrialSpec(exp="transfer", mode="frozen", eta=MAIN_ETA, net_seed=r, loop_response=g,
                                     pid=pid_gains[plan.track] if g == PID_ARM else None,
                                     train_track=plan.track, train_steps=s, steps=plan.transfer_steps, **w)
                           for g in (None,) + tuple(plan.gradient_arms)])
    return [[dataclasses.replace(t, engine=_engine(plan, t)) for t in job] for job in jobs]


def _engine(plan: Plan, spec: TrialSpec) -> str:
    # the delayed pairing and the loop response have no njit learner (rtcldl.sim.episode)
    return "kinematic" if spec.lag is not None or spec.loop_response is not None else plan.engine


#: The length of the measured response of the best PID's loop for the arm ``PID_ARM`` (the
#: paper preset's best PIDs ring for 80-400 ticks; beyond 150 samples a longer ``h`` cost 3x
#: the time and changed wavy's tail RMS by < 1 %).
PID_ARM_RESPONSE_LEN = 150

_CACHE: dict = {}


def make_track(spec: TrialSpec):
    """The :class:`Track` of a spec (built-in, variant or random)."""
    from rtcldl.sim.track import Track

    if spec.variant is None:
        return Track.builtin(spec.shape)
    if spec.shape == "random":
        return Track.random(spec.variant)
    return Track.variant(spec.shape, spec.variant)


def _world(spec: TrialSpec, config: SimConfig):
    """A World on the spec's track at its start, re-using this process's track and raster."""
    from rtcldl.sim.world import World

    key = (spec.track, config)
    if key not in _CACHE:
        if len(_CACHE) > 64:
            _CACHE.clear()
        tr = make_track(spec)
        _CACHE[key] = (tr, tr.rasterise(config))
    tr, raster = _CACHE[key]
    world = World(config, track=tr, seed=spec.world_seed, raster=raster)
    if spec.start:
        world.place(*tr.start_pose(spec.start))
    return world


def _learner(spec: TrialSpec, config: SimConfig, lconfig: LearnerConfig):
    from rtcldl.sim.trial import make_learner

    if spec.init is not None:
        lconfig = dataclasses.replace(lconfig, init=spec.init[1], init_scale=tuple(spec.init[2]))
    if spec.lag is not None:
        lconfig = dataclasses.replace(lconfig, lag=spec.lag)
    if spec.loop_response == PID_ARM:
        from rtcldl.sim.controllers import PID
        from rtcldl.sim.loopresponse import measured_loop_response

        key = ("h", config, spec.pid)
        if key not in _CACHE:
            _CACHE[key] = measured_loop_response(config, PID_ARM_RESPONSE_LEN, normalise="l1",
                                                 controller=PID(*spec.pid, dt=config.dt))
        return make_learner(config.n_predictors, spec.eta, spec.net_seed, lconfig, sim_config=config,
                            loop_response=_CACHE[key])
    if spec.loop_response is not None:
        lconfig = dataclasses.replace(lconfig, loop_response=spec.loop_response)
    return make_learner(config.n_predictors, spec.eta, spec.net_seed, lconfig, sim_config=config)


def _run_job(job: tuple[list[TrialSpec], SimConfig, LearnerConfig]) -> list[TrialRecord]:
    """Run one job (in a worker process); returns its records, success steps attached."""
    from rtcldl.sim.controllers import PID
    from rtcldl.sim.episode import run_episode
    from rtcldl.sim.trial import run_trial

    specs, config, lconfig = job
    out: list[TrialRecord] = []
    trained: dict = {}  # per learner (arm, PID, seed, ...): (learner, train result) for frozen trials
    reflex: dict = {}
    for spec in specs:
        t0 = time.perf_counter()
        learner = pid = None
        train_tail, train_lost = None, False
        run = run_episode if spec.engine == "njit" else run_trial
        if spec.mode == "learn":
            learner = _learner(spec, config, lconfig)
            if spec.pid is not None:  # learning on top of a PID reflex
                pid = PID(*spec.pid, dt=config.dt)
        elif spec.mode == "pid":
            pid = PID(*spec.pid, dt=config.dt)
        elif spec.mode == "frozen":
            pid = PID(*spec.pid, dt=config.dt) if spec.pid is not None else None
            key = (spec.loop_response, spec.pid, spec.net_seed, spec.eta, spec.init, spec.lag,
                   spec.train_track, spec.train_steps)
            if key not in trained:  # trained on the main track (on the PID, if any), then frozen
                learner = _learner(spec, config, lconfig)
                home = dataclasses.replace(spec, shape=spec.train_track, variant=None, start=0.0)
                res = run(_world(home, config), learner, spec.train_steps,
                          record_every=spec.train_steps, controller=pid)
                learner.learning = False
                trained[key] = (learner, res)
            learner, res = trained[key]
            learner.reset()
            train_tail, train_lost = res.tail_rms_error, bool(res.lost_line or res.diverged)
        res = run(_world(spec, config), learner, spec.steps, controller=pid,
                  record_every=spec.steps if spec.mode == "frozen" else 25)
        rec = TrialRecord(
            spec=spec, steps_run=res.steps_run, rms=res.rms_error, tail_rms=res.tail_rms_error,
            mean_abs=res.mean_abs_error, line_distance_rms_cm=res.line_distance_rms_cm,
            line_distance_max_cm=res.line_distance_max_cm, lost_line=bool(res.lost_line),
            diverged=bool(res.diverged), train_tail_rms=train_tail, train_lost=train_lost,
            mean_abs_action=float(np.mean(np.abs(res.action))) if res.steps_run else 0.0,
            wd_final=res.weight_distance[-1].copy() if len(res.wd_steps) else None)
        if spec.mode == "reflex":
            reflex[spec.world_key] = rec
        ref = reflex.get(spec.world_key)
        if ref is not None:
            rec.reflex_mean_abs, rec.reflex_rms, rec.reflex_tail_rms = ref.mean_abs, ref.rms, ref.tail_rms
            if ref.mean_abs > 0 and not ref.failed:
                rec.success_step = res.success_step(ref.mean_abs)
                if rec.train_lost:
                    rec.success_step = None
        keep = spec.keep
        if "error" in keep:
            rec.arrays["error"] = res.error.astype(np.float32)
        if "pose" in keep:
            rec.arrays["pose"] = res.pose.astype(np.float32)
        if "action" in keep:
            rec.arrays["action"] = res.action.astype(np.float32)
        if "wd" in keep and len(res.wd_steps):
            rec.arrays["wd_steps"], rec.arrays["wd"] = res.wd_steps, res.weight_distance
        if "w0" in keep and learner is not None:
            rec.arrays["w0"] = res.first_layer
            rec.arrays["w0_init"] = learner.network.initial_weights[0]
            gain = np.eye(1)  # the linearised network's gain from each input to A_P
            for w in reversed(learner.network.weights):
                gain = gain @ w
            rec.arrays["input_gain"] = gain[0]
        rec.wall_s = time.perf_counter() - t0
        out.append(rec)
    return out


def best_pid(records: list[TrialRecord], config: SimConfig) -> dict[str, tuple[float, float, float]]:
    """Per track, the grid point with the lowest tail RMS among those that follow the line
    (:func:`follow_distance`); ties go to the earlier grid point.  The reflex ``(1, 0, 0)``
    if no grid point follows the line."""
    lim = follow_distance(config)
    best: dict[str, tuple[float, tuple[float, float, float]]] = {}
    for r in records:
        if r.failed or not r.line_distance_max_cm <= lim:
            continue
        if r.shape not in best or r.tail_rms < best[r.shape][0]:
            best[r.shape] = (r.tail_rms, r.pid)
    shapes = {r.shape for r in records}
    return {s: (best[s][1] if s in best else (1.0, 0.0, 0.0)) for s in sorted(shapes)}


def _warm_up(config: SimConfig, lconfig: LearnerConfig) -> None:
    """Compile (or load) every numba kernel once here, so the workers find a warm cache."""
    from rtcldl.sim.episode import run_episode
    from rtcldl.sim.track import Track
    from rtcldl.sim.trial import make_learner, run_trial
    from rtcldl.sim.world import World

    world = World(config, track=Track.straight(200.0))
    run_trial(world, make_learner(config.n_predictors, 1e-3, 0, lconfig, sim_config=config), 3,
              record_every=1)
    run_episode(world, None, 3)  # one compiled specialisation serves every mode


def _run_jobs(jobs, executor, config, lconfig, tick) -> list[TrialRecord]:
    work = [(j, config, lconfig) for j in jobs]
    # longest first (the pool's tail is the last long job); results go back to plan order
    order = sorted(range(len(work)), key=lambda i: -sum(s.steps + s.train_steps for s in jobs[i]))
    out: list[Optional[list[TrialRecord]]] = [None] * len(work)
    for k, recs in executor.imap_unordered(_run_job, [work[i] for i in order]):
        out[order[k]] = recs
        tick(len(recs))
    return [r for recs in out for r in recs]


def run_study(plan: Plan | None = None, *, jobs: int | None = 2, dask: str | None = None,
              preset: str = "default",
              config: SimConfig | None = None, learner_config: LearnerConfig | None = None,
              progress: Callable[[int, int], None] | None = None) -> Study:
    """Run the PID grid, then every other trial of ``plan``, on ``jobs`` processes or a Dask
    cluster (``dask``: ``"local"`` or a scheduler address; see
    :func:`rtcldl.sim.executors.make_executor`).  The records do not depend on where they ran.

    ``config`` defaults to ``SimConfig.preset(preset)``.  ``progress(done, total)`` is
    called as trials finish.
    """
    from rtcldl.sim.executors import make_executor

    plan = plan or full_plan()
    if dask is not None:
        jobs = None
    elif isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be an int >= 1, got {jobs!r}")
    config = config or SimConfig.preset(preset)
    lconfig = learner_config or LearnerConfig()
    t0 = time.perf_counter()
    g_jobs = grid_jobs(plan)
    n_later = sum(map(len, plan_jobs(plan, {t: (1.0, 0.0, 0.0) for t in plan.tracks})))
    total = sum(map(len, g_jobs)) + n_later
    done = [0]

    def tick(n: int) -> None:
        done[0] += n
        if progress:
            progress(done[0], total)

    with make_executor(jobs, dask, warm_up=functools.partial(_warm_up, config, lconfig),
                       preload=("rtcldl.sim.reproduce", "rtcldl.sim.trial")) as ex:
        grid = _run_jobs(g_jobs, ex, config, lconfig, tick)
        gains = best_pid(grid, config)
        records = grid + _run_jobs(plan_jobs(plan, gains), ex, config, lconfig, tick)
        n_workers = ex.n_workers
    return Study(plan=plan, preset=preset if config == SimConfig.preset(preset) else "custom",
                 config=config, learner_config=lconfig, records=records, pid_gains=gains,
                 wall_time_s=time.perf_counter() - t0, jobs=n_workers)
