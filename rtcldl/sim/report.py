"""Verdicts on the paper's simulation claims, and ``results.md`` / ``results.json``.

Every claim is checked by a rule stated in its row, on the measured trials of
:func:`rtcldl.sim.reproduce.run_study`; nothing here is fitted to the paper.
"""
from __future__ import annotations

import json
import math
import os
from typing import Any

import numpy as np

from rtcldl.sim.config import SimConfig

__all__ = ["analyse", "write_results", "to_jsonable"]

REPRODUCED = "reproduced"
NOT_REPRODUCED = "not reproduced"
DIFFERS = "differs"


def _sel(trials: list[dict], **kw: Any) -> list[dict]:
    return [t for t in trials if all(t.get(k) == v for k, v in kw.items())]


def _q(values: list[float]) -> dict[str, float]:
    a = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if a.size == 0:
        return {"n": 0, "median": float("nan"), "q25": float("nan"), "q75": float("nan"),
                "min": float("nan"), "max": float("nan")}
    return {"n": int(a.size), "median": float(np.median(a)), "q25": float(np.percentile(a, 25)),
            "q75": float(np.percentile(a, 75)), "min": float(a.min()), "max": float(a.max())}


def _fmt(x: float, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{digits}g}"


def predictor_weight_profile(w: np.ndarray, n_predictors: int, n_filters: int) -> np.ndarray:
    """Mean ``|w|`` per predictor of a first-layer matrix ``(n_0, n_predictors*n_filters)``
    (channel-major inputs: predictor ``p`` owns columns ``p*K .. p*K+K-1``)."""
    a = np.abs(np.asarray(w, dtype=float)).reshape(w.shape[0], n_predictors, n_filters)
    return a.mean(axis=(0, 2))


def analyse(study: dict[str, Any]) -> dict[str, Any]:
    """Summaries and claim verdicts of a study (see :func:`rtcldl.sim.reproduce.run_study`)."""
    from scipy import stats

    trials = study["trials"]
    plan = study["plan"]
    cfg = study.get("sim_config") or SimConfig()
    main_track = plan["track"]
    etas = list(plan["etas"])
    eta_main = 1e-2
    claims: list[dict[str, Any]] = []
    summary: dict[str, Any] = {}

    reflex_main = _sel(trials, exp="reflex", track=main_track)
    reflex_main = [t for t in reflex_main if t["world_seed"] < plan["repeats"]]
    learn_main = _sel(trials, exp="sweep", eta=eta_main)
    r_rms = _q([t["rms"] for t in reflex_main])
    l_rms = _q([t["rms"] for t in learn_main])
    ratios = [t["rms"] / t["reflex_rms"] for t in learn_main if t["reflex_rms"]]
    ratio_q = _q(ratios)
    summary["main"] = {"reflex_rms": r_rms, "learn_rms": l_rms, "ratio": ratio_q}
    in_range = 0.05 <= r_rms["median"] <= 0.08
    claims.append({
        "claim": "Reflex-only RMS of E is 0.05-0.08",
        "paper": "0.05 (Fig. sim A), over 8e-2 (Fig. box C)",
        "measured": f"median {_fmt(r_rms['median'])} (range {_fmt(r_rms['min'])}-{_fmt(r_rms['max'])}, n={r_rms['n']})",
        "verdict": REPRODUCED if in_range else DIFFERS,
        "note": ("Absolute RMS depends on the sensor model: a reflex-only robot needs "
                 "E = kappa*V0*b/(2*alpha) to follow a bend of curvature kappa, so with V0 = 40, "
                 "alpha = 200 and a 10 cm wheel base the tracks' bends (radius 30-100 cm) call for "
                 "|E| of about 0.01-0.03. Compare the ratio below.") if not in_range else "",
    })
    claims.append({
        "claim": "Learning at eta = 1e-2 brings RMS to about 0.2 of the reflex (0.01-0.02 vs 0.05-0.08)",
        "paper": "ratio about 0.2 (0.125-0.4)",
        "measured": (f"ratio median {_fmt(ratio_q['median'])} (range {_fmt(ratio_q['min'])}-"
                     f"{_fmt(ratio_q['max'])}); learning RMS median {_fmt(l_rms['median'])}"),
        "verdict": REPRODUCED if ratio_q["median"] <= 0.3 else NOT_REPRODUCED,
        "note": "rule: median per-repeat ratio <= 0.3",
    })

    # every built-in track
    per_track = {}
    for tr in plan["tracks"]:
        lt = learn_main if tr == main_track else _sel(trials, exp="tracks", track=tr)
        rt = [t for t in _sel(trials, exp="reflex", track=tr) if t["world_seed"] < plan["repeats"]]
        rr = [t["rms"] / t["reflex_rms"] for t in lt if t["reflex_rms"]]
        per_track[tr] = {"reflex_rms": _q([t["rms"] for t in rt]),
                         "learn_rms": _q([t["rms"] for t in lt]), "ratio": _q(rr),
                         "max_ratio": max(rr) if rr else float("nan")}
    summary["tracks"] = per_track
    ok = all(v["max_ratio"] <= 0.3 for v in per_track.values())
    claims.append({
        "claim": "At eta = 1e-2 the learning RMS is <= 30 % of the reflex on every built-in track",
        "paper": "(issue requirement)",
        "measured": "; ".join(f"{k}: median {_fmt(v['ratio']['median'])}, worst {_fmt(v['max_ratio'])}"
                              for k, v in per_track.items()),
        "verdict": REPRODUCED if ok else NOT_REPRODUCED,
        "note": "rule: every repeat's ratio <= 0.3",
    })

    # sweep
    sweep = {}
    for eta in etas:
        ts = _sel(trials, exp="sweep", eta=eta)
        succ = [t["success_step"] for t in ts]
        sweep[eta] = {"rms": _q([t["rms"] for t in ts]),
                      "success": _q([s for s in succ if s is not None]),
                      "n_success": sum(s is not None for s in succ), "n": len(ts),
                      "lost_line": sum(bool(t["lost_line"]) for t in ts),
                      "diverged": sum(bool(t["diverged"]) for t in ts)}
    summary["sweep"] = {str(k): v for k, v in sweep.items()}
    meds = [sweep[e]["rms"]["median"] for e in etas]
    within = all(sweep[etas[i + 1]]["rms"]["median"] <= sweep[etas[i]]["rms"]["q75"]
                 for i in range(len(etas) - 1))
    all_rms = [(math.log10(e), t["rms"]) for e in etas for t in _sel(trials, exp="sweep", eta=e)]
    rho, p = stats.spearmanr([a for a, _ in all_rms], [b for _, b in all_rms]) if len(all_rms) > 2 else (float("nan"), float("nan"))
    below_reflex = all(sweep[e]["rms"]["q75"] < r_rms["q25"] for e in etas)
    claims.append({
        "claim": "RMS falls as eta rises (and every eta is below the reflex)",
        "paper": "gradual decrease from 1e-5 to 1e-1; all below the reflex",
        "measured": ("medians " + ", ".join(f"{e:g}: {_fmt(m)}" for e, m in zip(etas, meds))
                     + f"; Spearman rho(log eta, RMS) = {_fmt(rho)} (p = {_fmt(p, 2)}); "
                     + f"all below reflex: {below_reflex}"),
        "verdict": REPRODUCED if (within and rho < 0 and p < 0.05) else NOT_REPRODUCED,
        "note": "rule: each median <= the previous eta's upper quartile, and rho < 0 with p < 0.05",
    })
    # success vs eta
    pts = [(math.log10(e), math.log10(t["success_step"])) for e in etas
           for t in _sel(trials, exp="sweep", eta=e) if t["success_step"] is not None]
    if len(pts) >= 3 and len({a for a, _ in pts}) >= 2:
        slope, intercept, r_val, p_fit, _ = stats.linregress([a for a, _ in pts], [b for _, b in pts])
    else:
        slope = r_val = p_fit = float("nan")
    succ_meds = [(e, sweep[e]["success"]["median"]) for e in etas if sweep[e]["n_success"]]
    mono = all(succ_meds[i + 1][1] <= succ_meds[i][1] for i in range(len(succ_meds) - 1))
    claims.append({
        "claim": "Steps to success fall roughly exponentially as eta rises",
        "paper": "exponential decay over five learning rates (Fig. box B)",
        "measured": ("median steps " + ", ".join(
            f"{e:g}: {_fmt(sweep[e]['success']['median'], 4)} ({sweep[e]['n_success']}/{sweep[e]['n']})"
            for e in etas) + f"; fit log10(steps) = a + b log10(eta): b = {_fmt(slope)}, r = {_fmt(r_val)}"),
        "verdict": REPRODUCED if (len(succ_meds) >= 2 and mono and slope < 0 and p_fit < 0.05) else NOT_REPRODUCED,
        "note": "rule: medians non-increasing, fitted slope < 0 with p < 0.05 (successful trials only)",
    })
    hi = [t for e in etas if e >= 1e-3 for t in _sel(trials, exp="sweep", eta=e)]
    hi += _sel(trials, exp="tracks")
    n_hi_ok = sum(t["success_step"] is not None for t in hi)
    refl = _sel(trials, exp="reflex")
    n_ref_succ = sum(t["success_step"] is not None for t in refl)
    claims.append({
        "claim": "Every learning trial with eta >= 1e-3 reaches success; no reflex-only trial does",
        "paper": "(issue requirement; success as defined in DESIGN.md §4)",
        "measured": (f"{n_hi_ok}/{len(hi)} learning trials succeed; {n_ref_succ}/{len(refl)} reflex trials "
                     "meet the condition" + "".join(
                         f"; no success: {t['track']} eta = {t['eta']:g} seed {t['world_seed']} "
                         f"(RMS ratio {t['rms'] / t['reflex_rms']:.3g})"
                         for t in hi if t["success_step"] is None and t["reflex_rms"])),
        "verdict": REPRODUCED if (n_hi_ok == len(hi) and n_ref_succ == 0) else NOT_REPRODUCED,
        "note": "sweep eta >= 1e-3 and the other tracks' eta = 1e-2 trials",
    })
    # seeds
    seed_groups = {}
    for t in _sel(trials, exp="seeds"):
        seed_groups.setdefault(t["net_seed"], []).append(t)
    succ_by_seed = {s: [t["success_step"] for t in g] for s, g in sorted(seed_groups.items())}
    summary["seeds"] = {str(s): v for s, v in succ_by_seed.items()}
    groups = [[v for v in vals if v is not None] for vals in succ_by_seed.values()]
    n_fail = sum(v is None for vals in succ_by_seed.values() for v in vals)
    if len(groups) >= 2 and all(len(g) >= 2 for g in groups) and len({x for g in groups for x in g}) > 1:
        p_kw = stats.kruskal(*groups).pvalue
    else:
        p_kw = float("nan")
    claims.append({
        "claim": "The network's random seed makes no significant difference to the steps to success",
        "paper": "no significant difference over seeds 0-4 (Fig. box A)",
        "measured": ("median steps by seed " + ", ".join(
            f"{s}: {_fmt(float(np.median([v for v in vals if v is not None])) if any(v is not None for v in vals) else float('nan'), 4)}"
            for s, vals in succ_by_seed.items()) + f"; Kruskal-Wallis p = {_fmt(p_kw, 2)}; {n_fail} never succeeded"
            + (f"; largest / smallest seed median = {_fmt(max(map(np.median, groups)) / min(map(np.median, groups)))}"
               if groups and all(groups) else "")),
        "verdict": REPRODUCED if (math.isfinite(p_kw) and p_kw > 0.05 and n_fail == 0) else NOT_REPRODUCED,
        "note": ("rule: Kruskal-Wallis over seeds, p > 0.05, every trial succeeds. Each seed is "
                 "repeated over the same sensor-noise seeds, so even a small, consistent shift of "
                 "the success step is significant; success can only start where the track lets "
                 "the 100-step average of |E| drop, so success steps cluster by lap position."),
    })
    # first-layer weights
    nP = cfg.n_predictors
    K = study["learner_config"]["n_filters"]
    lat = np.array([(i + 0.5) * r.spacing for r in cfg.rows for i in range(r.n // 2)])
    w_trials = [t for t in learn_main if "w0" in t]
    weights_info: dict[str, Any] = {}
    if w_trials:
        prof = np.mean([predictor_weight_profile(t["w0"], nP, K) for t in w_trials], axis=0)
        dprof = np.mean([predictor_weight_profile(t["w0"] - t["w0_init"], nP, K) for t in w_trials], axis=0)
        rho_w, p_w = stats.spearmanr(lat, prof)
        rho_d, p_d = stats.spearmanr(lat, dprof)
        gains = np.array([np.asarray(t["input_gain"]).reshape(nP, K).sum(axis=1) for t in w_trials])
        gprof = np.abs(gains).mean(axis=0)
        rho_g, p_g = stats.spearmanr(lat, gprof)
        positive = float(np.mean(gains > 0))
        weights_info = {"lateral_cm": lat.tolist(), "mean_abs_w0": prof.tolist(),
                        "mean_abs_dw0": dprof.tolist(), "rho_w0": float(rho_w), "p_w0": float(p_w),
                        "rho_dw0": float(rho_d), "p_dw0": float(p_d),
                        "predictor_gain": gains.mean(axis=0).tolist(), "rho_gain": float(rho_g),
                        "p_gain": float(p_g), "fraction_gain_positive": positive}
        summary["first_layer"] = weights_info
        claims.append({
            "claim": "The outer predictors get the larger first-layer weights",
            "paper": "higher weights for outer predictors, smaller for inner (Fig. sim C)",
            "measured": (f"Spearman rho(lateral offset, mean |W0|) = {_fmt(rho_w)} (p = {_fmt(p_w, 2)}); "
                         f"of the learnt change |W0 - W0_init|: rho = {_fmt(rho_d)} (p = {_fmt(p_d, 2)}); "
                         f"of the network's gain dA_P/dP_i: rho = {_fmt(rho_g)} (p = {_fmt(p_g, 2)}), "
                         f"{100 * positive:.0f} % of the gains positive (steer towards the line)"),
            "verdict": REPRODUCED if (rho_w > 0 and p_w < 0.05) else (
                "partly: in the network's gain" if (rho_g > 0 and p_g < 0.05) else NOT_REPRODUCED),
            "note": ("per predictor: mean |w| over its 5 filters and the 12 first-layer neurons, "
                     "averaged over repeats; the gain dA_P/dP_i = sum over filters of W2 W1 W0 "
                     "(the linearised network at u = 0). The hidden layers move little from their "
                     "random U[-1, 1] init (see the weight-distance row), so |W0| stays mostly the "
                     "init; what the network learnt about each predictor shows in its gain."),
        })
    # weight distance per layer
    wd_final = [t["wd"][-1] for t in learn_main if "wd" in t and len(t["wd"])]
    if wd_final:
        wdm = np.median(np.array(wd_final), axis=0)
        summary["weight_distance_final"] = wdm.tolist()
        spread = float(wdm.max() / max(wdm.min(), 1e-300))
        claims.append({
            "claim": "All layers change their weights at a similar rate",
            "paper": "similar normalised weight distance in every layer (Fig. sim D)",
            "measured": "final ||W-W0||/||W0|| per layer (median): " + ", ".join(_fmt(x) for x in wdm),
            "verdict": REPRODUCED if spread < 10 else NOT_REPRODUCED,
            "note": "rule: largest / smallest layer distance < 10",
        })
    # lost line / divergence
    # the initialisation ablation runs non-default networks: not part of this claim
    base = [t for t in trials if t["exp"] != "inits"]
    learners = [t for t in base if t["mode"] != "reflex"]
    lost = [t for t in base if t["lost_line"]]
    div = [t for t in base if t["diverged"]]
    lost_by_eta = {}
    for t in lost + div:
        lost_by_eta[str(t["eta"])] = lost_by_eta.get(str(t["eta"]), 0) + 1
    claims.append({
        "claim": "No trial loses the line (or diverges) at the default gains",
        "paper": "(issue requirement)",
        "measured": f"{len(lost)} lost the line, {len(div)} diverged, of {len(base)} trials"
                    + (f" (by eta: {lost_by_eta})" if lost_by_eta else ""),
        "verdict": REPRODUCED if not lost and not div else NOT_REPRODUCED,
        "note": "",
    })
    # transfer
    tr_rows = []
    for t in _sel(trials, exp="transfer"):
        tr_rows.append({"train": t["train_track"], "test": t["track"], "rms": t["rms"],
                        "reflex_rms": t["reflex_rms"], "ratio": t["rms"] / t["reflex_rms"] if t["reflex_rms"] else float("nan"),
                        "lost_line": t["lost_line"]})
    pairs: dict[str, list[float]] = {}
    for r in tr_rows:
        pairs.setdefault(f"{r['train']}->{r['test']}", []).append(r["ratio"])
    summary["transfer"] = {k: _q(v) for k, v in pairs.items()}
    if pairs:
        worst = max(max(v) for v in pairs.values())
        claims.append({
            "claim": "A network trained on one track, run frozen on another, improves on the reflex there",
            "paper": "(issue requirement)",
            "measured": "; ".join(f"{k}: ratio median {_fmt(float(np.median(v)))}" for k, v in pairs.items()),
            "verdict": REPRODUCED if worst < 1.0 else NOT_REPRODUCED,
            "note": "rule: every frozen trial's RMS below the reflex's on the test track",
        })
    # initialisation ablation (not a claim of the paper: context for rows on weights)
    inits = {}
    lc = study["learner_config"]
    default_label = f"default: {lc['init']} scales {tuple(lc['init_scale']) if isinstance(lc['init_scale'], list) else lc['init_scale']}"
    groups_init = [(default_label, learn_main)] + [
        (v, _sel(trials, exp="inits", variant=v)) for v in dict.fromkeys(
            t["variant"] for t in trials if t["exp"] == "inits")]
    for label, ts in groups_init:
        if not ts:
            continue
        wdf = [t["wd_final"] for t in ts if "wd_final" in t]
        inits[label] = {
            "ratio": _q([t["rms"] / t["reflex_rms"] for t in ts if t["reflex_rms"]]),
            "success": _q([t["success_step"] for t in ts if t["success_step"] is not None]),
            "n_success": sum(t["success_step"] is not None for t in ts), "n": len(ts),
            "lost_line": sum(bool(t["lost_line"]) for t in ts),
            "wd_final": np.median(np.array(wdf), axis=0).tolist() if wdf else []}
    summary["inits"] = inits
    summary["n_trials"] = len(trials)
    summary["n_learning_trials"] = len(learners)
    return {"claims": claims, "summary": summary}


def to_jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays (and NaN) into plain JSON values."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_results(study: dict[str, Any], analysis: dict[str, Any], out_dir: str,
                  figures: list[str], wall_time_s: float) -> tuple[str, str]:
    """Write ``results.md`` and ``results.json`` into ``out_dir``; returns their paths."""
    plan = study["plan"]
    claims = analysis["claims"]
    lines = [
        "# rtcldl: reproduction of the paper's simulation results", "",
        f"Plan `{plan['name']}`: {plan['steps']} steps per trial, {plan['repeats']} repeats per condition, "
        f"track `{plan['track']}` (others: {', '.join(plan['tracks'])}); "
        f"{analysis['summary']['n_trials']} trials in {wall_time_s:.1f} s on {study['jobs']} processes.", "",
        "Units and gains: cm, s; dt = {dt} s, V0 = {v0} cm/s, alpha = {alpha}, beta = {beta}, "
        "wheel base {wheel_base} cm; E = G_L - G_R with error-sensor gain {error_gain}; "
        "sensor noise {noise_std} of full scale.".format(**study["config"]), "",
        "| # | claim | paper | measured | verdict |", "|---|---|---|---|---|",
    ]
    def cell(text: str) -> str:  # a literal "|" (as in ||W||) would split a table cell
        return str(text).replace("|", "\\|")

    for i, c in enumerate(claims, 1):
        lines.append(f"| {i} | {cell(c['claim'])} | {cell(c['paper'])} | {cell(c['measured'])} | "
                     f"**{cell(c['verdict'])}** |")
    lines += ["", "## Notes", ""]
    for i, c in enumerate(claims, 1):
        if c.get("note"):
            lines.append(f"{i}. {c['note']}")
    s = analysis["summary"]
    lines += ["", "## Learning-rate sweep (track `%s`)" % plan["track"], "",
              "| eta | RMS median [q25, q75] | success steps median | succeeded | lost line | diverged |",
              "|---|---|---|---|---|---|"]
    for eta, v in s["sweep"].items():
        lines.append(f"| {float(eta):g} | {_fmt(v['rms']['median'])} [{_fmt(v['rms']['q25'])}, "
                     f"{_fmt(v['rms']['q75'])}] | {_fmt(v['success']['median'], 4)} | "
                     f"{v['n_success']}/{v['n']} | {v['lost_line']} | {v['diverged']} |")
    lines += ["", f"Reflex RMS median: {_fmt(s['main']['reflex_rms']['median'])}.", "",
              "## Built-in tracks (eta = 1e-2)", "", "| track | reflex RMS | learning RMS | ratio median | worst ratio |",
              "|---|---|---|---|---|"]
    for tr, v in s["tracks"].items():
        lines.append(f"| {tr} | {_fmt(v['reflex_rms']['median'])} | {_fmt(v['learn_rms']['median'])} | "
                     f"{_fmt(v['ratio']['median'])} | {_fmt(v['max_ratio'])} |")
    if s.get("transfer"):
        lines += ["", "## Transfer: trained on one track, frozen on another", "",
                  "| train -> test | RMS ratio to the reflex (median) | n |", "|---|---|---|"]
        for k, v in s["transfer"].items():
            lines.append(f"| {k} | {_fmt(v['median'])} | {v['n']} |")
    if s.get("inits"):
        lines += ["", "## Ablation: network initialisation (eta = 1e-2, track `%s`)" % plan["track"], "",
                  "| initialisation | RMS ratio median [q25, q75] | success steps median | succeeded | "
                  "lost line | final weight distance per layer |", "|---|---|---|---|---|---|"]
        for k, v in s["inits"].items():
            lines.append(f"| {cell(k)} | {_fmt(v['ratio']['median'])} [{_fmt(v['ratio']['q25'])}, "
                         f"{_fmt(v['ratio']['q75'])}] | {_fmt(v['success']['median'], 4)} | "
                         f"{v['n_success']}/{v['n']} | {v['lost_line']} | "
                         + ", ".join(_fmt(x) for x in v["wd_final"]) + " |")
        lines += ["", "Reading guide: with smaller hidden weights (the all-positive and small-hidden "
                  "rows) the hidden layers move further from their initial values, but the output "
                  "layer learns from weaker hidden activity, so learning is slower; compare the "
                  "success steps and ratios with the default's. A small random output layer learns "
                  "about as the default does, which differs in starting as the exact reflex robot "
                  "(A_P = 0) whatever the seed. A layer initialised at zero reports its absolute "
                  "distance ||W|| (there is no ||W0|| to divide by)."]
    lines += ["", "## Figures", ""] + [f"- `{os.path.basename(f)}`" for f in figures] + [""]
    md = os.path.join(out_dir, "results.md")
    with open(md, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines))
    js = os.path.join(out_dir, "results.json")
    compact = [{k: v for k, v in t.items() if not isinstance(v, np.ndarray)} for t in study["trials"]]
    payload = {"plan": plan, "config": study["config"], "learner_config": study["learner_config"],
               "wall_time_s": wall_time_s, "jobs": study["jobs"], "claims": claims,
               "summary": analysis["summary"], "trials": compact, "figures": [os.path.basename(f) for f in figures]}
    with open(js, "w", encoding="utf-8") as fh:
        json.dump(to_jsonable(payload), fh, indent=1)
    return md, js
