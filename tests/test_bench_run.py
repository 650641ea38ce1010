"""bench/run.py builds its tables: tiny sizes, structure and values checked, no timing asserted."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench import run as bench_run  # noqa: E402
from bench._timing import interleaved  # noqa: E402
from bench.nets import NETS, flops_per_tick  # noqa: E402
from bench.sizes import SMOKE  # noqa: E402
from bench.table import Table  # noqa: E402

pytest.importorskip("pymunk")  # the sim section runs trials


def positive(v) -> bool:
    return isinstance(v, float) and math.isfinite(v) and v > 0


@pytest.fixture(scope="module")
def smoke():
    tables, data = bench_run.run_sections(SMOKE, ("tick", "profile", "scaling", "sim"), log=lambda *a, **k: None)
    return {t.title: t for t in tables}, data


def test_interleaved_takes_turns_and_uses_the_injected_clock():
    calls, now = [], [0]

    def clock():
        return now[0]

    def entry(name, cost_ns):
        def fn(n):
            calls.append((name, n))
            now[0] += cost_ns * n
        return fn

    t = interleaved({"a": entry("a", 10), "b": entry("b", 30)}, {"a": 4, "b": 2}, repeats=5,
                    warm={"a": 1, "b": 1}, clock=clock)
    assert calls[:2] == [("a", 1), ("b", 1)]  # warm-up first
    assert [c[0] for c in calls[2:]] == ["a", "b"] * 5  # A B A B ..., not A A A B B B
    assert t["a"].median == pytest.approx(10e-9) and t["b"].median == pytest.approx(30e-9)
    with pytest.raises(ValueError, match="repeats"):
        interleaved({"a": entry("a", 1)}, {"a": 1}, repeats=4)


def test_table_refuses_a_row_of_the_wrong_width():
    tab = Table("t", ["x", "y"])
    with pytest.raises(ValueError, match="2 cells"):
        tab.add(1.0)
    assert tab.rows == []


def test_flop_count_of_the_simulation_net():
    # 40 inputs -> 12 -> 6 -> 1: 558 weights, 78 of them above layer 0, 40 biquads
    assert flops_per_tick(NETS["simulation"]) == 9 * 40 + 4 * 558 + 2 * 78


def test_tick_tables(smoke):
    tables, data = smoke
    for name, spec in NETS.items():
        tab = next(t for t in tables.values() if t.title.startswith(f"Learner tick, {name} net"))
        assert tab.columns == ["implementation", "µs per tick", "× rtcldl step", "what it computes"]
        assert len(tab.rows) == 7 and all(len(r) == 4 for r in tab.rows)
        rows = {r[0]: r for r in tab.rows}
        step = rows["rtcldl fused tick from Python"]
        assert positive(step[1]) and step[2] == 1.0
        for label in ("rtcldl batch kernel, per tick", "NumPy twin"):
            assert positive(rows[label][1]) and positive(rows[label][2])
        for r in tab.rows[3:]:  # peers: measured, or a row saying how to install them
            assert (positive(r[1]) and positive(r[2])) or (r[1] is None and "not installed" in r[3])
        for key, ent in data["tick"][name]["entries"].items():
            if "agreement" in ent:  # torch computes rtcldl's tick
                assert ent["agreement"] < 1e-12, key


def test_profile_scaling_and_sim(smoke):
    tables, data = smoke
    prof = tables["Where a tick goes (profile)"]
    assert len(prof.rows) == 12 and all(positive(r[2]) for r in prof.rows)
    sc = tables["Scaling: time per tick against network size"]
    n = len(SMOKE.scaling_inputs) + len(SMOKE.scaling_depths)
    assert len(sc.rows) == n
    for r in sc.rows:
        assert all(positive(float(v)) for v in r[2:])
    assert positive(data["scaling"]["dot_rate_flops"]["njit"])
    sim = next(t for t in tables.values() if t.title.startswith("Simulation throughput"))
    kin = next(r for r in sim.rows if r[0] == "kinematic")
    assert positive(kin[1]) and positive(kin[2])
    njit = next(r for r in sim.rows if r[0] == "njit")
    assert positive(njit[1]) or "pending" in njit[-1]
    assert len(sim.columns) == 6 and all(len(r) == 6 for r in sim.rows)


def test_targets_table(smoke):
    tables, _ = smoke
    tab = tables["Targets (this 2-core machine; ratios measured side by side)"]
    assert len(tab.rows) == 12
    assert {r[3] for r in tab.rows} <= {"met", "MISSED", "-"}
    assert tab.rows[0][3] in ("met", "MISSED")  # the fused tick is always measured


def test_main_writes_json_and_plots(tmp_path, capsys):
    rc = bench_run.main(["--smoke", "--only", "scaling", "--json", str(tmp_path / "b.json"),
                         "--plots", str(tmp_path / "plots")])
    assert rc == 0
    out = capsys.readouterr().out
    assert "### Scaling" in out and "### Targets" in out
    data = json.loads((tmp_path / "b.json").read_text())
    assert data["scaling"]["points"] and data["machine"]["cores"] >= 1
    png = tmp_path / "plots" / "scaling.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(SystemExit):
        bench_run.main(["--smoke", "--only", "nonsense"])


def test_width_ab_pads_every_layer_to_four_and_times_both_nets(capsys):
    from bench import width_ab

    nets = width_ab.specs()
    assert nets[11] == NETS["robot"]
    assert all(n % 4 == 0 for n in nets[12].layers) and nets[12].n_inputs % 4 == 0
    assert len(nets[12].layers) == len(nets[11].layers)
    w11, w12 = (sum(o * i for o, i in nets[w].weights) for w in (11, 12))
    assert w12 / w11 == pytest.approx(4368 / 3883)
    assert width_ab.main(["--ticks", "20", "--repeats", "1"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line.split()[-1] for line in out[:2]] == ["us/tick", "us/tick"]
    assert positive(float(out[-1].split()[-1]))
