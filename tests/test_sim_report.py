"""The study runner and the verdict rules (a tiny plan, one process)."""
import copy

import numpy as np
import pytest

from rtcldl.sim.report import analyse, predictor_weight_profile, write_results
from rtcldl.sim.reproduce import Plan, run_study, trial_specs


@pytest.fixture(scope="module")
def study():
    plan = Plan(steps=600, repeats=2, seed_repeats=2, n_seeds=2, etas=(1e-4, 1e-2, 1e-1),
                transfer_pairs=(("wavy", "oval"),), transfer_repeats=1, name="tiny",
                init_variants=(("positive", "uniform", (0.1, 0.1, 0.1)),))
    return run_study(plan, jobs=1)


def _claim(analysis, start):
    return next(c for c in analysis["claims"] if c["claim"].startswith(start))


def test_specs_cover_every_experiment():
    specs = trial_specs(Plan(repeats=2, seed_repeats=2, n_seeds=3, transfer_repeats=1,
                             transfer_pairs=(("wavy", "oval"),)))
    exps = {s["exp"] for s in specs}
    assert exps == {"reflex", "sweep", "tracks", "seeds", "transfer", "inits"}
    assert len({s["id"] for s in specs}) == len(specs)
    # every learning trial has a reflex reference on its track with its noise seed
    refs = {(s["track"], s["world_seed"]) for s in specs if s["mode"] == "reflex"}
    assert all((s["track"], s["world_seed"]) in refs for s in specs if s["mode"] != "reflex")


def test_study_results_and_success_pairing(study):
    trials = study["trials"]
    assert len(trials) == len(trial_specs(Plan(**{k: v for k, v in study["plan"].items()})))
    for t in trials:
        assert t["steps_run"] == 600 and t["reflex_mean_abs"] > 0
    assert all(t["success_step"] is None for t in trials if t["mode"] == "reflex")
    fast = [t for t in trials if t["exp"] == "sweep" and t["eta"] == 1e-1]
    assert all(t["success_step"] is not None for t in fast)
    assert [t for t in trials if t["exp"] == "transfer"][0]["train_rms"] > 0


def test_verdicts_follow_the_data(study):
    a = analyse(study)
    assert _claim(a, "No trial loses")["verdict"] == "reproduced"
    assert _claim(a, "RMS falls")["verdict"] == "reproduced"
    # the same rules on doctored data give the opposite verdicts
    bad = copy.deepcopy(study)
    bad["trials"][0]["lost_line"] = True
    for t in bad["trials"]:
        if t["exp"] == "sweep":
            t["rms"] = 0.05 * (1 + np.log10(t["eta"]) + 5)  # grows with eta
    b = analyse(bad)
    assert _claim(b, "No trial loses")["verdict"] == "not reproduced"
    assert _claim(b, "RMS falls")["verdict"] == "not reproduced"
    assert _claim(b, "Learning at eta = 1e-2")["verdict"] == "not reproduced"


def test_init_ablation_runs_the_other_network(study):
    a = analyse(study)
    inits = a["summary"]["inits"]
    assert len(inits) == 2 and "positive" in inits
    pos = [t for t in study["trials"] if t["exp"] == "inits"]
    base = [t for t in study["trials"] if t["exp"] == "sweep" and t["eta"] == 1e-2]
    # same seeds, different initial weights: different trials (the override reached the learner)
    assert {t["world_seed"] for t in pos} == {t["world_seed"] for t in base}
    assert all(p["rms"] != b["rms"] for p, b in zip(pos, base))
    # a non-default network's lost line does not count against the default gains
    bad = copy.deepcopy(study)
    for t in bad["trials"]:
        if t["exp"] == "inits":
            t["lost_line"] = True
    assert _claim(analyse(bad), "No trial loses")["verdict"] == "reproduced"


def test_write_results(study, tmp_path):
    a = analyse(study)
    md, js = write_results(study, a, str(tmp_path), [], 1.0)
    text = open(md).read()
    assert text.count("| **") == len(a["claims"])
    import re

    rows = [l for l in text.splitlines() if re.match(r"\| \d+ \|", l)]
    assert len(rows) == len(a["claims"])
    for row in rows:  # five cells: no stray "|" from ||W|| or |E| splits a row
        assert len(re.findall(r"(?<!\\)\|", row)) == 6, row
    import json

    d = json.load(open(js))
    assert d["plan"]["name"] == "tiny" and len(d["trials"]) == len(study["trials"])


def test_predictor_weight_profile_is_channel_major():
    w = np.zeros((3, 8 * 5))
    w[:, 5 * 2:5 * 3] = 1.0  # predictor 2's five filters
    prof = predictor_weight_profile(w, 8, 5)
    assert prof[2] == 1.0 and prof.sum() == 1.0
