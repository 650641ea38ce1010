"""Save/load: versioned .npz round trips continue bit for bit; bad files raise ValueError
with a clear message; the write is atomic (temporary file, then rename)."""
from __future__ import annotations

import json
import os

import numpy as np
import pytest

from rtcldl import ClosedLoopLearner, FilterBank, Network
from rtcldl._io import FORMAT_VERSION

EF = ([0.5, 0.3], [1.0, -0.4])


def _learner(kind="iir", ef=None, lag=1, sizes=(5, 3), c=None, bias=False):
    if kind == "iir":
        bank = FilterBank(3, 4, 3, 10)
    elif kind == "delay":
        bank = FilterBank.delay_line(3, 4)
    else:
        bank = FilterBank.from_sos([[0.3, 0.1, 0.0, 1.0, -0.5, 0.1],
                                    [1.0, 0.0, 0.0, 1.0, -0.2, 0.0]], 3)
    net = Network(bank.n_outputs, list(sizes), activation=["relu", "sigmoid_centered"],
                  learning_rate=[0.03, 0.05], seed=4, bias=bias, bias_learning_rate=0.02,
                  input_gains=[0.5, 1.0], propagation="backprop" if lag else "local")
    return ClosedLoopLearner(bank, net, output_weights=c, error_filter=ef, lag=lag)


def _data(T=60, seed=0, n_out=3):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(T, 3)), rng.normal(size=(T, n_out)) * 0.3


def no_temp_files(d):
    return [p for p in os.listdir(d) if p.endswith(".tmp")] == []


@pytest.mark.parametrize("cfg", [
    dict(),
    dict(ef=EF, lag=0, c=[1.0, 3.0, 5.0]),
    dict(kind="delay", ef=np.array([[0.2, 0.1, 0.0, 1.0, -0.5, 0.1]]), bias=True),
    dict(kind="sos", sizes=(4, 1), lag=0),
    dict(ef=([0.0, 0.0, 0.0, 1.0, 0.5], [1.0, -0.3]), lag=1),
], ids=["plain", "ef-lag0-c", "delay-sos-ef-bias", "from_sos-1out", "ef-with-delay"])
def test_learner_round_trip_continues_bit_for_bit(tmp_path, cfg):
    lrn = _learner(**cfg)
    n_out = lrn.network.n_outputs
    P, E = _data(n_out=n_out)
    lrn.run(P[:30], E[:30])
    lrn.learning = True
    path = tmp_path / "learner.npz"
    lrn.save(path)
    assert no_temp_files(tmp_path)
    back = ClosedLoopLearner.load(path)
    assert back.lag == lrn.lag and back.ticks == lrn.ticks
    assert back.kernel_args[0].tobytes() == lrn.kernel_args[0].tobytes()
    np.testing.assert_array_equal(back.kernel_args[1], lrn.kernel_args[1])
    for a, b in zip(back.network.initial_weights, lrn.network.initial_weights):
        assert a.tobytes() == b.tobytes()
    np.testing.assert_array_equal(back.output_weights, lrn.output_weights)
    if lrn.error_filter is None:
        assert back.error_filter is None
    else:
        np.testing.assert_array_equal(back.error_filter, lrn.error_filter)
    assert back.filterbank.kind == lrn.filterbank.kind
    a = lrn.run(P[30:], E[30:])
    b = np.array([back.step(p, e) for p, e in zip(P[30:], E[30:])])
    assert a.tobytes() == b.tobytes()
    assert back.kernel_args[0].tobytes() == lrn.kernel_args[0].tobytes()
    for wa, wb in zip(lrn.network.weights, back.network.weights):
        assert wa.tobytes() == wb.tobytes()
    np.testing.assert_array_equal(back.network.weight_distance(), lrn.network.weight_distance())


def test_frozen_learner_round_trip(tmp_path):
    lrn = _learner(ef=EF)
    P, E = _data()
    lrn.run(P[:10], E[:10])
    lrn.learning = False
    lrn.save(tmp_path / "f.npz")
    back = ClosedLoopLearner.load(tmp_path / "f.npz")
    assert back.learning is False
    assert lrn.run(P[10:], E[10:]).tobytes() == back.run(P[10:], E[10:]).tobytes()


def test_network_round_trip(tmp_path):
    net = Network(6, [5, 4, 2], activation=["tanh", "relu", "linear"], learning_rate=[0.1, 0.02, 0.03],
                  seed=8, init="normal", bias=True, bias_learning_rate=0.05,
                  input_gains=[0.01, 1.0, 2.0], propagation="local")
    rng = np.random.default_rng(0)
    for _ in range(20):
        net.forward(rng.normal(size=6))
        net.learn(rng.normal(size=2) * 0.1)
    net.forward(rng.normal(size=6))
    path = tmp_path / "net.npz"
    net.save(str(path))            # str or PathLike
    assert no_temp_files(tmp_path)
    back = Network.load(path)
    assert back.kernel_args[0].tobytes() == net.kernel_args[0].tobytes()
    assert back.activations == net.activations and back.propagation == "local"
    assert back.learning_rate == net.learning_rate and back.updates == net.updates
    for a, b in zip(back.initial_weights, net.initial_weights):
        assert a.tobytes() == b.tobytes()
    back.learn(0.2)               # the stored forward pass survives the round trip
    net.learn(0.2)
    for _ in range(20):
        u, e = rng.normal(size=6), rng.normal(size=2)
        assert net.forward(u).tobytes() == back.forward(u).tobytes()
        net.learn(e)
        back.learn(e)
    assert back.kernel_args[0].tobytes() == net.kernel_args[0].tobytes()


def test_any_file_name_and_empty_run(tmp_path):
    lrn = _learner()
    lrn.save(tmp_path / "model.bin")          # no .npz appended
    assert sorted(os.listdir(tmp_path)) == ["model.bin"]
    back = ClosedLoopLearner.load(tmp_path / "model.bin")
    assert back.run(np.zeros((0, 3)), np.zeros(0)).shape == (0,)
    assert back.ticks == 0


def test_save_overwrites_atomically_and_cleans_up_on_failure(tmp_path, monkeypatch):
    net = Network(3, [2], seed=0)
    path = tmp_path / "n.npz"
    net.save(path)
    good = path.read_bytes()
    net2 = Network(3, [2], seed=1)
    net2.save(path)                           # overwrite through the rename
    assert path.read_bytes() != good and no_temp_files(tmp_path)
    good = path.read_bytes()

    def boom(*a, **k):
        raise OSError("disk full")
    monkeypatch.setattr(np, "savez", boom)
    with pytest.raises(OSError, match="disk full"):
        Network(3, [2], seed=5).save(path)
    assert path.read_bytes() == good          # the old file is intact
    assert no_temp_files(tmp_path)            # and no temporary file is left behind
    monkeypatch.undo()
    assert Network.load(path).weights[0].tobytes() == net2.weights[0].tobytes()


# --- bad files -----------------------------------------------------------------------------------
@pytest.fixture()
def saved(tmp_path):
    lrn = _learner(ef=EF)
    lrn.run(*_data(T=5))
    p_l = tmp_path / "l.npz"
    lrn.save(p_l)
    net = Network(4, [3, 1], seed=0)
    p_n = tmp_path / "n.npz"
    net.save(p_n)
    return p_l, p_n


def _rewrite(src, dst, drop=(), header=None, extra=None):
    with np.load(src) as d:
        arrays = {k: d[k] for k in d.files if k not in drop}
    if header is not None:
        h = json.loads(str(arrays["__header__"]))
        header(h)
        arrays["__header__"] = np.array(json.dumps(h))
    arrays.update(extra or {})
    np.savez(dst, **arrays)
    return dst


def test_truncated_file(saved, tmp_path):
    for src, cls in zip(saved, (ClosedLoopLearner, Network)):
        data = src.read_bytes()
        for n in (0, 10, len(data) // 2, len(data) - 10):
            bad = tmp_path / f"trunc{n}.npz"
            bad.write_bytes(data[:n])
            with pytest.raises(ValueError, match="trunc"):
                cls.load(bad)


def test_foreign_and_garbage_files(tmp_path):
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, weights=np.ones(3))
    for cls in (Network, ClosedLoopLearner):
        with pytest.raises(ValueError, match="not an rtcldl file"):
            cls.load(foreign)
    other = tmp_path / "other.npz"
    np.savez(other, __header__=np.array(json.dumps({"format": "something", "kind": "Network"})))
    with pytest.raises(ValueError, match="not an rtcldl file"):
        Network.load(other)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"this is not a zip file at all" * 10)
    with pytest.raises(ValueError, match="junk"):
        Network.load(junk)
    pickled = tmp_path / "pickled.npz"
    np.savez(pickled, __header__=np.array([{"a": 1}], dtype=object))
    with pytest.raises(ValueError):
        Network.load(pickled)
    bad_json = tmp_path / "badjson.npz"
    np.savez(bad_json, __header__=np.array("{not json"))
    with pytest.raises(ValueError, match="header"):
        Network.load(bad_json)
    with pytest.raises(FileNotFoundError):
        Network.load(tmp_path / "missing.npz")


def test_plain_npy_file_is_refused_with_value_error(tmp_path):
    npy = tmp_path / "plain.npy"
    np.save(npy, np.ones(3))
    with pytest.raises(ValueError, match="plain.npy"):
        Network.load(npy)


def test_header_that_is_not_a_json_object(tmp_path):
    for text in ("[1, 2]", "5", '"rtcldl"', "null"):
        f = tmp_path / "h.npz"
        np.savez(f, __header__=np.array(text))
        with pytest.raises(ValueError):
            Network.load(f)


def test_wrong_kind(saved):
    p_l, p_n = saved
    with pytest.raises(ValueError, match="ClosedLoopLearner"):
        Network.load(p_l)
    with pytest.raises(ValueError, match="Network"):
        ClosedLoopLearner.load(p_n)


def test_wrong_version(saved, tmp_path):
    p_l, p_n = saved
    for v in (FORMAT_VERSION + 1, 0, None, "1"):
        def setv(h, v=v):
            h["version"] = v
        bad = _rewrite(p_n, tmp_path / "v.npz", header=setv)
        with pytest.raises(ValueError, match="version"):
            Network.load(bad)
        bad = _rewrite(p_l, tmp_path / "vl.npz", header=setv)
        with pytest.raises(ValueError, match="version"):
            ClosedLoopLearner.load(bad)


@pytest.mark.parametrize("which,drop", [
    (0, "learner_state"), (0, "net_W_init_0"), (0, "net_W_init_1"), (0, "net_state"),
    (1, "state"), (1, "W_init_1"), (0, "__header__"), (1, "__header__"),
])
def test_missing_arrays(saved, tmp_path, which, drop):
    bad = _rewrite(saved[which], tmp_path / "m.npz", drop=(drop,))
    cls = (ClosedLoopLearner, Network)[which]
    with pytest.raises(ValueError, match="missing|header") as info:
        cls.load(bad)
    if drop != "__header__":
        assert drop in str(info.value)


@pytest.mark.parametrize("which,key,value", [
    (0, "learner_state", np.ones(7)),
    (0, "net_W_init_0", np.ones((2, 2))),
    (1, "state", np.ones(3)),
    (1, "W_init_0", np.array(["a"] * 12).reshape(3, 4)),
])
def test_wrong_array_shape_or_dtype(saved, tmp_path, which, key, value):
    bad = _rewrite(saved[which], tmp_path / "s.npz", extra={key: value})
    cls = (ClosedLoopLearner, Network)[which]
    with pytest.raises(ValueError, match=key):
        cls.load(bad)


@pytest.mark.parametrize("mutate", [
    lambda h: h["config"]["network"].update(activation="softmax"),
    lambda h: h["config"]["network"].pop("layer_sizes"),
    lambda h: h["config"]["filterbank"].update(q=0.2),
    lambda h: h["config"]["filterbank"].update(type="chebyshev"),
    lambda h: h["config"].update(lag=3),
    lambda h: h["config"].update(error_filter=[[1, 0, 0, 1, -3.0, 2.0]]),
    lambda h: h["config"].pop("network"),
    lambda h: h.update(config=[1, 2]),
])
def test_invalid_configuration(saved, tmp_path, mutate):
    bad = _rewrite(saved[0], tmp_path / "c.npz", header=mutate)
    with pytest.raises(ValueError):
        ClosedLoopLearner.load(bad)


@pytest.mark.parametrize("mutate", [
    lambda h: h["config"].update(activation="softmax"),
    lambda h: h["config"].update(n_inputs=0),
    lambda h: h["config"].pop("n_inputs"),
    lambda h: h["config"].update(bogus=1),
])
def test_invalid_network_configuration(saved, tmp_path, mutate):
    bad = _rewrite(saved[1], tmp_path / "c.npz", header=mutate)
    with pytest.raises(ValueError, match="configuration"):
        Network.load(bad)
