"""The layout specification: where every number of a bank, a network and a learner lives.

Every object keeps its numbers in one C-contiguous float64 ``state`` array
and describes where things are in one int64 ``layout`` array, so a kernel call
from Python unboxes two arrays instead of dozens.  Each object's state is
declared **once**, below, as a :class:`Record`: named integer entries (sizes,
codes) followed by named state fields with their shapes, in state order.  From
that declaration come

* the int64 layout (:meth:`Record.build`, used by the Python constructors),
* the named NumPy views the Python objects hold (:meth:`Record.views`),
* the index constants (``BANK_*``, ``NET_*``, ``LAY_*``, ``LRN_*``: ``Record.slot``)
  that the kernel accessors at the end of this file read: one per record kind
  (``_bank_arrays``; ``_net_arrays``, ``_layer_record``/``_layer_arrays`` with
  ``_layer_input``/``_network_output``; ``_learner_parts``/``_learner_arrays``),
  each returning borrowed views (``_intrinsics.view1d``).  An accessor ``_x`` is
  the kernel-internal twin of a public kernel ``x`` that returns owned views.

Nothing else computes an offset.  Runs of named scalars inside the state (a
layer's parameters, the network's and the learner's counters) are
:class:`Scalars` blocks.  The state order is part of the saved-file format
(``save`` writes the flat state): append, never reorder.

Records
-------
``BANK``     ``[kind, n_channels, n_filters, size | coef (K, 6), zi (m*K, 2), out (m*K)]``
``NET``      ``[n_layers, n_inputs, n_outputs, propagation, size |
             scalars (NS), input (n_inputs), error (n_outputs)]``, then one ``LAYER`` per layer
``LAYER``    ``[n, m, act, bias | W (n, m), b (n), s (n), y (n), d (n), par (PAR)]``
``LEARNER``  ``[n_outputs, n_sections, lag, bank_size, net_size, bank_layout, bank_layout_len,
             net_layout, net_layout_len | bank, net, c (n_outputs), ef_coef (n_sections, 6),
             ef_state (n_outputs, n_sections, 2), scalars (LS)]``, then the bank's and the
             network's own layouts
"""
from __future__ import annotations

import math

import numpy as np

from ._intrinsics import all_finite, view1d, view1d_i64, view2d
from ._jit import kernel


class Scalars:
    """A run of named float64 scalars inside a state array.

    ``spare`` unnamed slots at the end keep a saved state's length when a name
    is retired.
    """

    def __init__(self, *names: str, spare: int = 0):
        self.names = names
        self.length = len(names) + spare

    def slot(self, *names: str) -> tuple[int, ...] | int:
        """Index of each name (one int for one name)."""
        out = tuple(self.names.index(n) for n in names)
        return out[0] if len(out) == 1 else out


class Record:
    """One record of an int64 layout and the state fields it locates.

    Parameters
    ----------
    ints : sequence of str
        Integer entries of the record (sizes, codes), in layout order.
    fields : sequence of (str, shape)
        State fields in state order.  A shape entry is an int, the name of one
        of ``ints``, a product of names (``"n_channels*n_filters"``) or a
        :class:`Scalars` block (its length).  Each field gets the layout entry
        ``off_<name>``, after the ints.
    """

    def __init__(self, ints, fields):
        self.ints = tuple(ints)
        self.fields = tuple((name, tuple(shape)) for name, shape in fields)
        names = self.ints + tuple(f"off_{name}" for name, _ in self.fields)
        self._slots = {n: i for i, n in enumerate(names)}
        self.length = len(names)

    def slot(self, *names: str) -> tuple[int, ...] | int:
        """Layout index of each name (an int name, or a field name for its offset)."""
        out = tuple(self._slots[n if n in self.ints else f"off_{n}"] for n in names)
        return out[0] if len(out) == 1 else out

    def shape(self, field: str, ints) -> tuple[int, ...]:
        """Shape of ``field`` given the record's integer entries (a mapping or a layout record)."""
        def get(name):
            return int(ints[name] if isinstance(ints, dict) else ints[self._slots[name]])

        def dim(d):
            if isinstance(d, Scalars):
                return d.length
            if isinstance(d, str):
                return math.prod(get(n) for n in d.split("*"))
            return int(d)

        return tuple(dim(d) for d in dict(self.fields)[field])

    def build(self, ints: dict, offset: int) -> tuple[np.ndarray, int]:
        """The int64 record for ``ints``, its fields placed from ``offset`` on; also the end."""
        rec = np.zeros(self.length, dtype=np.int64)
        for name in self.ints:
            rec[self._slots[name]] = ints[name]
        for name, _ in self.fields:
            rec[self._slots[f"off_{name}"]] = offset
            offset += math.prod(self.shape(name, ints))
        return rec, offset

    def views(self, rec: np.ndarray, state: np.ndarray) -> dict[str, np.ndarray]:
        """NumPy views of every field of the record ``rec`` inside ``state``."""
        out = {}
        for name, _ in self.fields:
            shape = self.shape(name, rec)
            o = int(rec[self._slots[f"off_{name}"]])
            out[name] = state[o:o + math.prod(shape)].reshape(shape)
        return out


# --- the declarations ----------------------------------------------------------
#: A layer's parameters (``par``): learning rates, input gain, and the divergence
#: check's running upper bound of ``max|W|`` and bound of this update's largest change.
PAR = Scalars("eta", "eta_bias", "gain", "wbound", "step")
#: The network's counters: weight updates applied, and 1.0 once a forward pass filled s, y.
NS = Scalars("updates", "has_forward", spare=2)
#: The learner's scalars: learning on/off, the last tick's status code, ticks
#: completed, and the one-slot buffer a scalar error is written to.
LS = Scalars("learning", "status", "ticks", "error_slot")

BANK = Record(("kind", "n_channels", "n_filters", "size"),
              (("coef", ("n_filters", 6)), ("zi", ("n_channels*n_filters", 2)),
               ("out", ("n_channels*n_filters",))))
NET = Record(("n_layers", "n_inputs", "n_outputs", "propagation", "size"),
             (("scalars", (NS,)), ("input", ("n_inputs",)), ("error", ("n_outputs",))))
LAYER = Record(("n", "m", "act", "bias"),
               (("W", ("n", "m")), ("b", ("n",)), ("s", ("n",)), ("y", ("n",)), ("d", ("n",)),
                ("par", (PAR,))))
LEARNER = Record(("n_outputs", "n_sections", "lag", "bank_size", "net_size", "bank_layout",
                  "bank_layout_len", "net_layout", "net_layout_len"),
                 (("bank", ("bank_size",)), ("net", ("net_size",)), ("c", ("n_outputs",)),
                  ("ef_coef", ("n_sections", 6)), ("ef_state", ("n_outputs", "n_sections", 2)),
                  ("scalars", (LS,))))

# --- index constants for the kernels (numba reads module globals as constants) ---
BANK_KIND, BANK_NCH, BANK_NF, BANK_SIZE = BANK.slot("kind", "n_channels", "n_filters", "size")
BANK_OFF_COEF, BANK_OFF_STATE, BANK_OFF_OUT = BANK.slot("coef", "zi", "out")
BANK_LAYOUT_LEN = BANK.length

NET_NLAYERS, NET_NIN, NET_NOUT, NET_PROP, NET_SIZE = NET.slot(
    "n_layers", "n_inputs", "n_outputs", "propagation", "size")
NET_OFF_SCALARS, NET_OFF_INPUT, NET_OFF_ERR = NET.slot("scalars", "input", "error")
NET_HDR = NET.length           # the layer records follow the header

LAY_N, LAY_M, LAY_ACT, LAY_BIAS = LAYER.slot("n", "m", "act", "bias")
LAY_OFF_W, LAY_OFF_B, LAY_OFF_S, LAY_OFF_Y, LAY_OFF_D, LAY_OFF_PAR = LAYER.slot(
    "W", "b", "s", "y", "d", "par")
LAYER_REC = LAYER.length

PAR_ETA, PAR_ETA_B, PAR_GAIN, PAR_WBOUND, PAR_STEP = PAR.slot(
    "eta", "eta_bias", "gain", "wbound", "step")
PAR_LEN = PAR.length

NS_UPDATES, NS_HAS_FORWARD = NS.slot("updates", "has_forward")
NS_LEN = NS.length

(LRN_NOUT, LRN_NSEC, LRN_LAG, LRN_LEN_BANK, LRN_LEN_NET, LRN_LOFF_BANK, LRN_LLEN_BANK,
 LRN_LOFF_NET, LRN_LLEN_NET) = LEARNER.slot(*LEARNER.ints)
LRN_OFF_BANK, LRN_OFF_NET, LRN_OFF_C, LRN_OFF_EFCOEF, LRN_OFF_EFSTATE, LRN_OFF_SCALARS = \
    LEARNER.slot("bank", "net", "c", "ef_coef", "ef_state", "scalars")
LRN_HDR = LEARNER.length       # the bank's and the network's layouts follow

LS_LEARNING, LS_STATUS, LS_TICKS, LS_ERROR_SLOT = LS.slot(
    "learning", "status", "ticks", "error_slot")
LS_LEN = LS.length


def layer_record(layout: np.ndarray, l: int) -> np.ndarray:
    """Layer ``l``'s record inside a network layout (the Python twin of the kernel accessor)."""
    return layout[NET_HDR + l * LAYER_REC:NET_HDR + (l + 1) * LAYER_REC]


# --- codes -----------------------------------------------------------------------
KIND_IIR = 0
KIND_DELAY = 1

PROP_BACKPROP = 0
PROP_LOCAL = 1

ACT_TANH = 0
ACT_SIGMOID_CENTERED = 1
ACT_LINEAR = 2
ACT_RELU = 3

# Status codes returned by kernels (and left in the learner's ``status`` scalar).
OK = 0
ERR_X_SHAPE = 1
ERR_X_NONFINITE = 2
ERR_E_NONFINITE = 3
ERR_E_SHAPE = 4
ERR_OUTPUT_NONFINITE = 5
ERR_NO_FORWARD = 6
ERR_DIVERGED = 100     # + layer index


# --- the kernel accessors: the only readers of the records' offsets ----------------------
@kernel
def _input_status(x, n) -> int:
    """``OK``, ``ERR_X_SHAPE`` (``x`` has not ``n`` entries) or ``ERR_X_NONFINITE``."""
    if x.shape[0] != n:
        return ERR_X_SHAPE
    if not all_finite(x):
        return ERR_X_NONFINITE
    return OK


@kernel
def _bank_arrays(state, layout):
    """Borrowed ``(coef, zi, out)`` of a bank: ``(K, 6)`` SOS, ``(m*K, 2)`` filter state and
    the ``(m*K,)`` output (for a delay line, the delay line itself)."""
    n = layout[BANK_NCH] * layout[BANK_NF]
    return (view2d(state, layout[BANK_OFF_COEF], layout[BANK_NF], 6),
            view2d(state, layout[BANK_OFF_STATE], n, 2),
            view1d(state, layout[BANK_OFF_OUT], n))


@kernel
def _net_arrays(state, layout):
    """Borrowed ``(scalars, input, error)`` of a network's header fields."""
    return (view1d(state, layout[NET_OFF_SCALARS], NS_LEN),
            view1d(state, layout[NET_OFF_INPUT], layout[NET_NIN]),
            view1d(state, layout[NET_OFF_ERR], layout[NET_NOUT]))


@kernel
def _layer_record(layout, l):
    """Layer ``l``'s ``LAYER`` record (``LAY_*`` entries) inside a network layout."""
    return view1d(layout, NET_HDR + l * LAYER_REC, LAYER_REC)


@kernel
def _layer_arrays(state, layout, l):
    """Borrowed ``(W, b, s, y, d, par)`` of layer ``l``."""
    rec = _layer_record(layout, l)
    n = rec[LAY_N]
    return (view2d(state, rec[LAY_OFF_W], n, rec[LAY_M]),
            view1d(state, rec[LAY_OFF_B], n),
            view1d(state, rec[LAY_OFF_S], n),
            view1d(state, rec[LAY_OFF_Y], n),
            view1d(state, rec[LAY_OFF_D], n),
            view1d(state, rec[LAY_OFF_PAR], PAR_LEN))


@kernel
def _layer_input(state, layout, l):
    """Borrowed view of what layer ``l`` reads (the stored input, or ``y`` of ``l-1``)."""
    if l == 0:
        return _net_arrays(state, layout)[1]
    rec = _layer_record(layout, l - 1)
    return view1d(state, rec[LAY_OFF_Y], rec[LAY_N])


@kernel
def _network_output(state, layout):
    """Borrowed view of ``y`` of the last layer."""
    rec = _layer_record(layout, layout[NET_NLAYERS] - 1)
    return view1d(state, rec[LAY_OFF_Y], rec[LAY_N])


def pack_learner(layout: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One zeroed buffer ``[n | layout (n int64 entries, bit for bit) | state (size)]`` for a
    learner, and its ``(layout, state)`` views: a step from Python then unboxes one array
    (``kernels.learner_step``, which reads it back with :func:`_packed_learner`)."""
    n = layout.shape[0]
    packed = np.zeros(1 + n + size)
    packed[0] = n
    lay = packed[1:1 + n].view(np.int64)
    lay[:] = layout
    return packed, lay, packed[1 + n:]


@kernel
def _packed_learner(packed):
    """Borrowed ``(state, layout)`` of a learner's packed buffer (:func:`pack_learner`)."""
    n = int(packed[0])
    return view1d(packed, 1 + n, packed.shape[0] - 1 - n), view1d_i64(packed, 1, n)


@kernel
def _learner_parts(state, layout):
    """Borrowed ``(bank_state, bank_layout, net_state, net_layout)`` of a learner."""
    return (view1d(state, layout[LRN_OFF_BANK], layout[LRN_LEN_BANK]),
            view1d(layout, layout[LRN_LOFF_BANK], layout[LRN_LLEN_BANK]),
            view1d(state, layout[LRN_OFF_NET], layout[LRN_LEN_NET]),
            view1d(layout, layout[LRN_LOFF_NET], layout[LRN_LLEN_NET]))


@kernel
def _learner_arrays(state, layout):
    """Borrowed ``(c, ef_coef, ef_state, scalars)`` of a learner.

    ``c`` is ``(n_out,)``, ``ef_coef`` the ``(n_sections, 6)`` error-filter SOS,
    ``ef_state`` the flat ``n_out * n_sections * 2`` filter state (channel ``k``
    starts at ``2 * n_sections * k``), ``scalars`` the ``LS_*`` entries.
    """
    n_out = layout[LRN_NOUT]
    nsec = layout[LRN_NSEC]
    return (view1d(state, layout[LRN_OFF_C], n_out),
            view2d(state, layout[LRN_OFF_EFCOEF], nsec, 6),
            view1d(state, layout[LRN_OFF_EFSTATE], 2 * nsec * n_out),
            view1d(state, layout[LRN_OFF_SCALARS], LS_LEN))
