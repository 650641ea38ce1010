"""``rtcldl sim`` and ``rtcldl reproduce``: JSON schema, outputs, clean failures."""
import json
import os
import subprocess
import sys

import pytest

from rtcldl.cli import main

SIM_KEYS = {"mode": str, "steps": int, "learning_rate": float, "seed": int, "track": str,
            "rms_error": float, "mean_abs_error": float, "reflex_mean_abs_error": float,
            "lost_line": bool, "wall_time_s": float, "tail_rms_error": float,
            "line_distance_rms_cm": float, "line_distance_max_cm": float, "preset": str}


def _json(capsys, argv):
    assert main(argv) == 0
    out = capsys.readouterr().out
    lines = [l for l in out.splitlines() if l.strip()]
    assert len(lines) == 1, out  # one JSON object, nothing else on stdout
    return json.loads(lines[0])


def test_sim_json_schema_learn(capsys):
    d = _json(capsys, ["sim", "--mode", "learn", "--steps", "1200", "--seed", "3", "--json"])
    for k, t in SIM_KEYS.items():
        assert isinstance(d[k], t), k
    assert "success_step" in d and (d["success_step"] is None or isinstance(d["success_step"], int))
    assert d["mode"] == "learn" and d["steps"] == 1200 and d["seed"] == 3 and d["track"] == "wavy"
    assert d["learning_rate"] == 0.01
    assert d["rms_error"] < d["reflex_rms_error"]
    assert d["lost_line"] is False


def test_sim_json_pid_on_the_paper_preset(capsys):
    d = _json(capsys, ["sim", "--preset", "paper", "--mode", "pid", "--kp", "1", "--ki", "3",
                       "--kd", "0.04", "--steps", "600", "--json"])
    for k, t in SIM_KEYS.items():
        assert isinstance(d[k], t), k
    assert d["preset"] == "paper" and d["pid"] == [1.0, 3.0, 0.04] and d["learning_rate"] == 0.0
    assert not d["lost_line"] and d["line_distance_max_cm"] < 3.0
    # kp = 1, ki = kd = 0 is the reflex itself, bit for bit
    r = _json(capsys, ["sim", "--preset", "paper", "--mode", "pid", "--steps", "300", "--json"])
    assert r["rms_error"] == r["reflex_rms_error"] and r["tail_rms_error"] == r["reflex_tail_rms_error"]


def test_sim_json_reflex_mode_and_dynamic_engine(capsys):
    d = _json(capsys, ["sim", "--mode", "reflex", "--steps", "400", "--engine", "dynamic",
                       "--track", "oval", "--json"])
    assert d["mode"] == "reflex" and d["learning_rate"] == 0.0 and d["track"] == "oval"
    assert d["mean_abs_error"] == pytest.approx(d["reflex_mean_abs_error"])
    assert d["success_step"] is None


def test_sim_out_writes_traces_and_figures(tmp_path, capsys):
    out = tmp_path / "run"
    d = _json(capsys, ["sim", "--steps", "300", "--out", str(out), "--json"])
    names = {os.path.basename(f) for f in d["files"]}
    assert {"trace.csv", "reflex_trace.csv", "trajectory.png", "error.png",
            "trajectory_vs_reflex.png"} <= names
    for f in d["files"]:
        assert os.path.getsize(f) > 0
    header = open(out / "trace.csv").readline().strip().split(",")
    assert header[:9] == ["step", "t_s", "x_cm", "y_cm", "heading_rad", "E", "A_P", "v_left", "v_right"]
    assert json.load(open(out / "summary.json"))["steps"] == 300


def test_sim_csv_track(tmp_path, capsys):
    import math

    p = tmp_path / "loop.csv"
    p.write_text("x,y\n" + "\n".join(f"{90 * math.cos(a / 50 * 2 * math.pi):.3f},"
                                     f"{60 * math.sin(a / 50 * 2 * math.pi):.3f}" for a in range(50)))
    d = _json(capsys, ["sim", "--mode", "reflex", "--steps", "500", "--track", str(p), "--json"])
    assert d["track"] == "loop" and not d["lost_line"]


@pytest.mark.parametrize("content", ["0,0\n1,1\n", "x,y\n0,0\nabc,1\n", "0,0\n100,0\n0,100\n100,100\n",
                                     "0,0\n1e7,0\n1e7,1e7\n"])
def test_bad_track_file_fails_cleanly(tmp_path, capsys, content):
    p = tmp_path / "bad.csv"
    p.write_text(content)
    assert main(["sim", "--track", str(p), "--json"]) == 1
    cap = capsys.readouterr()
    assert cap.out == ""
    assert "rtcldl sim: error:" in cap.err and "bad.csv" in cap.err


def test_bad_track_file_from_the_shell_has_no_traceback(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("x,y\n0,0\nabc,1\n")
    proc = subprocess.run([sys.executable, "-m", "rtcldl.cli", "sim", "--track", str(p), "--json"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and proc.stdout == ""
    assert "rtcldl sim: error:" in proc.stderr and "Traceback" not in proc.stderr


def test_unknown_track_name_fails_cleanly(capsys):
    assert main(["sim", "--track", "no-such-track"]) == 1
    err = capsys.readouterr().err
    assert "neither a built-in track" in err


def test_bad_numbers_are_usage_errors(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["sim", "--steps", "0"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit):
        main(["sim", "--learning-rate", "nan"])


def test_reproduce_quick_end_to_end(tmp_path):
    """The README's main job (shortened: 2 worlds, 1500-step trials): figures, results.md and
    results.json with a verdict per claim."""
    out = tmp_path / "results"
    proc = subprocess.run([sys.executable, "-m", "rtcldl.cli", "reproduce", "--quick", "--out",
                           str(out), "--json", "--docs-figure", str(tmp_path / "docs" / "fig.png"),
                           "--steps", "1500", "--repeats", "2"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    d = json.loads(proc.stdout)
    assert d["plan"] == "quick" and d["n_trials"] > 20
    for name in ("fig_sim.png", "fig_box.png", "fig_tracking.png", "fig_tracks.png",
                 "fig_anticipation.png", "results.md", "results.json"):
        assert (out / name).stat().st_size > 0, name
    assert (tmp_path / "docs" / "fig.png").stat().st_size > 0
    res = json.load(open(out / "results.json"))
    # a verdict per claim; only the rows of arms this plan does not run are "reported"
    verdicts = {c["verdict"] for c in res["claims"] if not c["detail"].startswith("not run")}
    assert verdicts <= {"reproduced", "not reproduced", "partly: in the network's gain"}
    assert all(c["verdict"] == "reported" for c in res["claims"] if c["detail"].startswith("not run"))
    assert len(res["claims"]) >= 15
    md = (out / "results.md").read_text()
    assert "| # | claim | rule | paper | measured | verdict |" in md
    assert "Learning beats the best non-predictive controller" in md
    assert set(res["pid_gains"]) == {"wavy", "oval", "twisty"}
    assert {"tail_rms", "line_distance_max_cm", "tail_ratio"} <= set(res["trials"][0])
    assert "trial" in proc.stderr  # the tqdm progress bar went to stderr
    # the learning trials of the quick plan learn; reflex trials never "succeed"
    trials = res["trials"]
    assert all(t["success_step"] is None for t in trials if t["mode"] == "reflex")
    assert any(t["success_step"] is not None for t in trials if t["mode"] == "learn")


def test_import_boundaries():
    """pymunk/cv2/matplotlib/tqdm stay out of ``import rtcldl``; the sim never imports the CLI,
    z-space or matplotlib until a figure is drawn."""
    code = ("import sys, rtcldl\n"
            "heavy = ('pymunk', 'cv2', 'matplotlib', 'tqdm', 'rtcldl.sim')\n"
            "assert not [m for m in sys.modules if m.startswith(heavy)], 'core'\n"
            "import rtcldl.sim\n"
            "bad = [m for m in sys.modules if m.startswith(('rtcldl.cli', 'rtcldl.zspace', 'matplotlib', 'tqdm'))]\n"
            "assert not bad, bad\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


def test_reproduce_options_parse():
    from rtcldl.cli import build_parser

    a = build_parser().parse_args(["reproduce", "--quick", "--steps", "7000", "--repeats", "4",
                                   "--jobs", "1", "--out", "x", "--preset", "paper"])
    assert (a.quick, a.steps, a.repeats, a.jobs, a.out, a.preset) == (True, 7000, 4, 1, "x", "paper")
    with pytest.raises(SystemExit):
        build_parser().parse_args(["reproduce", "--preset", "nope"])
    with pytest.raises(SystemExit):
        build_parser().parse_args(["reproduce", "--jobs", "0"])
