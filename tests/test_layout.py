"""The layout specification: records tile the state exactly, and every view derives from them."""
from __future__ import annotations

import numpy as np
import pytest

from rtcldl import ClosedLoopLearner, FilterBank, Network, kernels as K
from rtcldl.kernels import layout as L


def _learner(nsec_filter=True, bias=True):
    bank = FilterBank(3, 4, 3, 10)
    net = Network(bank.n_outputs, [5, 4, 2], bias=bias, seed=1)
    return ClosedLoopLearner(bank, net, error_filter=([0.5, 0.3], [1.0, -0.4]) if nsec_filter else None)


def _cover(record, rec, size):
    """Mark every element each field of ``record`` occupies; return the count per element."""
    count = np.zeros(size, int)
    for name, _ in record.fields:
        o = int(rec[record.slot(name)])
        count[o:o + int(np.prod(record.shape(name, rec)))] += 1
    return count


@pytest.mark.parametrize("ef", [True, False])
def test_fields_tile_each_state_exactly_once(ef):
    lrn = _learner(ef)
    state, layout = lrn.kernel_args
    head = layout[:L.LRN_HDR]
    np.testing.assert_array_equal(_cover(L.LEARNER, head, state.size), 1)
    bs, bl, ns, nl = K.learner_parts(state, layout)
    np.testing.assert_array_equal(_cover(L.BANK, bl, bs.size), 1)
    net_count = _cover(L.NET, nl[:L.NET_HDR], ns.size)
    for l in range(int(nl[L.NET_NLAYERS])):
        net_count += _cover(L.LAYER, L.layer_record(nl, l), ns.size)
    np.testing.assert_array_equal(net_count, 1)
    assert int(bl[L.BANK_SIZE]) == bs.size and int(nl[L.NET_SIZE]) == ns.size


def test_python_views_and_kernel_views_are_the_same_memory():
    lrn = _learner()
    net = lrn.network
    ns, nl = net.kernel_args
    for l, py in enumerate(net._layers):
        for name, kv in zip(("W", "b", "s", "y", "d", "par"), K.layer_views(ns, nl, l)):
            assert kv.shape == py[name].shape and np.shares_memory(kv, py[name])
            assert kv.ctypes.data == py[name].ctypes.data
    bs, bl = lrn.filterbank.kernel_args
    assert K.bank_output(bs, bl).ctypes.data == lrn.filterbank._out.ctypes.data
    # the learner's arrays are views of its one state array
    state = lrn.kernel_args[0]
    for arr in (ns, bs, lrn._c, lrn._ef_state, lrn._scalars):
        assert np.shares_memory(arr, state)


def test_slots_are_distinct_and_named():
    for rec in (L.BANK, L.NET, L.LAYER, L.LEARNER):
        names = list(rec.ints) + [f for f, _ in rec.fields]
        slots = [rec.slot(n) for n in names]
        assert sorted(slots) == list(range(rec.length))
    assert (L.LAY_OFF_W, L.LAY_N, L.PAR_WBOUND, L.LS_ERROR_SLOT) == (
        L.LAYER.slot("W"), L.LAYER.slot("n"), L.PAR.slot("wbound"), L.LS.slot("error_slot"))
    with pytest.raises(KeyError):
        L.LAYER.slot("weights")


def test_build_and_views_roundtrip():
    rec, end = L.BANK.build({"kind": L.KIND_IIR, "n_channels": 2, "n_filters": 3, "size": 0}, 10)
    assert end == 10 + 3 * 6 + 6 * 2 + 6
    state = np.arange(end, dtype=float)
    v = L.BANK.views(rec, state)
    assert v["coef"].shape == (3, 6) and v["zi"].shape == (6, 2) and v["out"].shape == (6,)
    assert v["coef"][0, 0] == 10.0 and v["out"][-1] == end - 1
