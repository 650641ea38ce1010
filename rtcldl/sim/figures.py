"""Figures (matplotlib, Agg backend, imported lazily): the paper's sim, box and tracking
figures from a study, and the two figures of a single trial."""
from __future__ import annotations

import os
from typing import Any

import numpy as np

__all__ = ["study_figures", "trial_figures", "trajectory_figure", "overview_figure"]


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _track_image(ax, raster) -> None:
    ax.imshow(raster.image, cmap="gray", origin="lower", extent=raster.extent, vmin=0, vmax=1,
              interpolation="bilinear")
    ax.set_aspect("equal")
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")


def _tightest_bend(track) -> tuple[float, float]:
    k = np.abs(track.curvature())
    i = int(np.argmax(k))
    return float(track.points[i, 0]), float(track.points[i, 1])


def trajectory_figure(raster, trajectories: list[tuple[str, np.ndarray, str]], path: str,
                      title: str = "", track=None, zoom: float = 8.0) -> str:
    """Trajectories ``(label, pose (n, 3), colour)`` over the track raster.

    Left: the whole track with every trajectory.  With ``track`` given, a
    second panel zooms (``+/- zoom`` cm) on its tightest bend, where the
    reflex-only robot lags and the learning robot should not.
    """
    plt = _plt()
    n = 2 if track is not None else 1
    fig, axes = plt.subplots(1, n, figsize=(5.6 * n, 5.2), squeeze=False)
    panels = [(axes[0, 0], None)]
    if track is not None:
        panels.append((axes[0, 1], _tightest_bend(track)))
    for ax, centre in panels:
        _track_image(ax, raster)
        for label, pose, colour in trajectories:
            ax.plot(pose[:, 0], pose[:, 1], color=colour, lw=0.8 if centre is None else 0.6,
                    alpha=0.85, label=label)
        if centre is None:
            ax.plot(trajectories[0][1][0, 0], trajectories[0][1][0, 1], "o", color="k", ms=4)
            ax.set_title("whole track (axle path)", fontsize=9)
        else:
            ax.set_xlim(centre[0] - zoom, centre[0] + zoom)
            ax.set_ylim(centre[1] - zoom, centre[1] + zoom)
            ax.set_title("zoom: the tightest bend (every lap)", fontsize=9)
    axes[0, 0].legend(fontsize=8, loc="center")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def trial_figures(result, raster, out_dir: str, dt: float, track=None) -> list[str]:
    """For ``rtcldl sim --out``: the trajectory over the track and E (and A_P) over time."""
    plt = _plt()
    paths = [trajectory_figure(raster, [(f"{result.mode} on {result.track}", result.pose,
                                         "tab:red" if result.mode == "reflex" else "tab:blue")],
                               os.path.join(out_dir, "trajectory.png"), track=track)]
    t = np.arange(result.steps_run) * dt
    fig, ax = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    ax[0].plot(t, result.error, lw=0.5, color="k")
    ax[0].set_ylabel("E")
    ax[0].set_title(f"{result.mode}, eta = {result.learning_rate:g}: RMS(E) = {result.rms_error:.4g}")
    ax[1].plot(t, result.action, lw=0.5, color="tab:blue")
    ax[1].set_ylabel("A_P")
    ax[1].set_xlabel("time (s)")
    fig.tight_layout()
    p = os.path.join(out_dir, "error.png")
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    return paths


def overview_figure(raster, track, reflex: dict, learn: dict, dt: float, path: str,
                    title: str = "") -> str:
    """README figure: trajectories over the track, a zoom on the tightest bend, and E over time
    (``reflex``/``learn`` are dicts with ``pose``, ``error`` and ``rms``)."""
    plt = _plt()
    fig = plt.figure(figsize=(13, 4.6))
    gs = fig.add_gridspec(1, 3, width_ratios=[1, 1, 1.6])
    a0, a1, a2 = fig.add_subplot(gs[0]), fig.add_subplot(gs[1]), fig.add_subplot(gs[2])
    cx, cy = _tightest_bend(track)
    for ax, zoom in ((a0, None), (a1, 8.0)):
        _track_image(ax, raster)
        ax.plot(reflex["pose"][:, 0], reflex["pose"][:, 1], color="tab:red", lw=0.7, label="reflex only")
        ax.plot(learn["pose"][:, 0], learn["pose"][:, 1], color="tab:blue", lw=0.7, label="learning")
        if zoom:
            ax.set_xlim(cx - zoom, cx + zoom)
            ax.set_ylim(cy - zoom, cy + zoom)
            ax.set_title("tightest bend, every lap", fontsize=9)
        else:
            ax.plot([cx], [cy], "s", mfc="none", mec="k", ms=10)
            ax.set_title("axle paths (box: zoomed bend)", fontsize=9)
    a0.legend(fontsize=8, loc="center")
    n = min(len(reflex["error"]), len(learn["error"]))
    t = np.arange(n) * dt
    a2.plot(t, reflex["error"][:n], color="tab:red", lw=0.5, label=f"reflex only, RMS {reflex['rms']:.3g}")
    a2.plot(t, learn["error"][:n], color="tab:blue", lw=0.5, label=f"learning, RMS {learn['rms']:.3g}")
    a2.set_xlabel("time (s)")
    a2.set_ylabel("E = G_L - G_R")
    a2.legend(fontsize=8, loc="upper right")
    a2.set_title("closed-loop error", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _mean_trace(trials: list[dict]) -> np.ndarray:
    n = min(len(t["error"]) for t in trials)
    return np.mean([t["error"][:n] for t in trials], axis=0)


def study_figures(study: dict[str, Any], analysis: dict[str, Any], out_dir: str) -> list[str]:
    """Write fig_sim.png, fig_box.png, fig_tracking.png and fig_tracks.png; return the paths."""
    from rtcldl.sim.track import Track

    plt = _plt()
    trials = study["trials"]
    plan = study["plan"]
    cfg = study["sim_config"]
    dt = cfg.dt
    paths = []
    main = plan["track"]
    reflex = [t for t in trials if t["exp"] == "reflex" and t["track"] == main and "error" in t]
    learn = [t for t in trials if t["exp"] == "sweep" and t["eta"] == 1e-2 and "error" in t]

    # --- Fig. sim: A, B error averaged over repeats; C first-layer map; D weight distance
    fig, ax = plt.subplots(2, 2, figsize=(11, 7.5))
    for a, group, label in ((ax[0, 0], reflex, "A: reflex only"), (ax[0, 1], learn, "B: learning, eta = 1e-2")):
        if group:
            m = _mean_trace(group)
            a.plot(np.arange(len(m)) * dt, m, lw=0.5, color="k")
            a.set_title(f"{label} (mean of {len(group)}; RMS of each: median "
                        f"{np.median([t['rms'] for t in group]):.3g})", fontsize=9)
        a.set_xlabel("time (s)")
        a.set_ylabel("E (mean over repeats)")
    lim = max([np.abs(_mean_trace(g)).max() for g in (reflex, learn) if g] + [1e-9])
    for a in (ax[0, 0], ax[0, 1]):
        a.set_ylim(-1.05 * lim, 1.05 * lim)
    w_trials = [t for t in learn if "w0" in t]
    if w_trials:
        K = study["learner_config"]["n_filters"]
        nP = cfg.n_predictors
        # |W0| by predictor (rows) and filter (columns), summed over the first layer's neurons
        maps = [np.abs(t["w0"]).reshape(t["w0"].shape[0], nP, K).sum(axis=0) for t in w_trials]
        dmaps = [np.abs(t["w0"] - t["w0_init"]).reshape(t["w0"].shape[0], nP, K).sum(axis=0)
                 for t in w_trials]
        both = np.hstack([np.mean(maps, axis=0) / np.max(np.mean(maps, axis=0)),
                          np.full((nP, 1), np.nan),
                          np.mean(dmaps, axis=0) / max(np.max(np.mean(dmaps, axis=0)), 1e-300)])
        ax[1, 0].imshow(both, cmap="gray", vmin=0, vmax=1, aspect="auto")
        ax[1, 0].set_yticks(range(nP))
        ax[1, 0].set_yticklabels(cfg.predictor_labels(), fontsize=7)
        ax[1, 0].set_xticks(list(range(K)) + [K + 1 + k for k in range(K)])
        ax[1, 0].set_xticklabels([f"f{k}" for k in range(K)] * 2, fontsize=7)
        ax[1, 0].set_title("C: first layer |W0| (left), learnt change |W0 - W0_init| (right);\n"
                           "summed over neurons, normalised, white = largest", fontsize=9)
    wd_trials = [t for t in learn if "wd" in t and len(t["wd"])]
    if wd_trials:
        for l in range(wd_trials[0]["wd"].shape[1]):
            n = min(len(t["wd"]) for t in wd_trials)
            m = np.median([t["wd"][:n, l] for t in wd_trials], axis=0)
            ax[1, 1].plot(wd_trials[0]["wd_steps"][:n] * dt, m, label=f"layer {l}")
        ax[1, 1].set_yscale("log")
        ax[1, 1].legend(fontsize=8)
        ax[1, 1].set_xlabel("time (s)")
        ax[1, 1].set_ylabel("||W - W0|| / ||W0|| (median)")
        ax[1, 1].set_title("D: weight distance per layer (a layer initialised at zero:\n"
                           "absolute distance ||W||)", fontsize=9)
    fig.tight_layout()
    p = os.path.join(out_dir, "fig_sim.png")
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)

    # --- Fig. box: A success by seed; B success by eta; C RMS by eta + reflex
    etas = plan["etas"]
    fig, ax = plt.subplots(1, 3, figsize=(14, 4.5))
    seeds = sorted({t["net_seed"] for t in trials if t["exp"] == "seeds"})
    data = [[t["success_step"] for t in trials if t["exp"] == "seeds" and t["net_seed"] == s
             and t["success_step"] is not None] for s in seeds]
    if seeds:
        ax[0].boxplot(data, tick_labels=[str(s) for s in seeds])
    ax[0].set_xlabel("network seed")
    ax[0].set_ylabel("steps to success")
    ax[0].set_title("A: seeds (eta = 1e-2)", fontsize=9)
    data = [[t["success_step"] for t in trials if t["exp"] == "sweep" and t["eta"] == e
             and t["success_step"] is not None] for e in etas]
    pos = [i for i, d in enumerate(data) if d]
    if pos:
        ax[1].boxplot([data[i] for i in pos], positions=pos)
    ax[1].set_xticks(range(len(etas)))
    ax[1].set_xticklabels([f"{e:g}\n({len(d)}/{plan['repeats']})" for e, d in zip(etas, data)])
    ax[1].set_yscale("log")
    ax[1].set_xlabel("eta (succeeded / trials)")
    ax[1].set_ylabel("steps to success")
    ax[1].set_title("B: learning rate vs steps to success", fontsize=9)
    rms_data = [[t["rms"] for t in trials if t["exp"] == "reflex" and t["track"] == main
                 and t["world_seed"] < plan["repeats"]]]
    rms_data += [[t["rms"] for t in trials if t["exp"] == "sweep" and t["eta"] == e] for e in etas]
    ax[2].boxplot(rms_data, tick_labels=["reflex"] + [f"{e:g}" for e in etas])
    ax[2].set_ylabel("RMS of E")
    ax[2].set_xlabel("eta")
    ax[2].set_title("C: RMS of E per learning rate", fontsize=9)
    fig.tight_layout()
    p = os.path.join(out_dir, "fig_box.png")
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)

    # --- Fig. tracking B: trajectories of a reflex and a learning trial
    traj_r = next((t for t in reflex if "pose" in t), None)
    traj_l = next((t for t in learn if "pose" in t), None)
    if traj_r is not None and traj_l is not None:
        tr = Track.resolve(main)
        raster = tr.rasterise(cfg)
        p = trajectory_figure(raster, [(f"reflex only (RMS {traj_r['rms']:.3g})", traj_r["pose"], "tab:red"),
                                       (f"learning, eta = 1e-2 (RMS {traj_l['rms']:.3g})", traj_l["pose"], "tab:blue")],
                              os.path.join(out_dir, "fig_tracking.png"),
                              title=f"track '{main}', {plan['steps']} steps, seed 0", track=tr)
        paths.append(p)
        paths.append(overview_figure(raster, tr, traj_r, traj_l, dt, os.path.join(out_dir, "fig_overview.png"),
                                     title=f"rtcldl: line follower on '{main}', reflex only vs closed-loop "
                                           f"deep learning (eta = 1e-2, {plan['steps']} steps)"))

    # --- every track, and transfer
    s = analysis["summary"]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    names = list(s["tracks"])
    ax[0].bar(names, [s["tracks"][n]["ratio"]["median"] for n in names], color="tab:blue")
    ax[0].axhline(0.3, color="k", ls="--", lw=0.8)
    ax[0].set_ylabel("RMS ratio learning / reflex (median)")
    ax[0].set_title("eta = 1e-2 on every built-in track", fontsize=9)
    if s.get("transfer"):
        ks = list(s["transfer"])
        ax[1].bar(ks, [s["transfer"][k]["median"] for k in ks], color="tab:green")
        ax[1].axhline(1.0, color="k", ls="--", lw=0.8)
        ax[1].set_ylabel("RMS ratio frozen / reflex (median)")
        ax[1].tick_params(axis="x", labelrotation=30, labelsize=7)
    ax[1].set_title("trained on one track, frozen on another", fontsize=9)
    fig.tight_layout()
    p = os.path.join(out_dir, "fig_tracks.png")
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    return paths
