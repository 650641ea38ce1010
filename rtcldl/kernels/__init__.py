"""Numba kernels of rtcldl: plain functions on plain arrays.

Every kernel here is an ``@njit(cache=True)`` function that a user can call
from Python or from their own ``@njit`` code.  Objects of the library
(``FilterBank``, ``Network``, ``ClosedLoopLearner``) keep all their numbers in
one flat float64 ``state`` array plus an int64 ``layout`` array; their
``kernel_args`` attribute hands you that pair.

Layers of kernels
-----------------
Primitives (arrays in, arrays out):
    ``sos_bank_step``, ``delay_bank_step``, ``sos_filter_step``,
    ``activate``, ``activate_derivative``, ``dense_forward``, ``output_deltas``,
    ``backprop_deltas``, ``local_deltas``, ``dense_update``, ``bias_update``,
    ``backprop_update``/``local_update`` (deltas and update in one pass; ``backprop_update_c``
    is the same for C-contiguous arrays in eight-lane vectors, as the network kernels use).
Object kernels (``state, layout`` first; one-tick and batch entry points):
    filter bank: ``bank_step``, ``bank_output``, ``bank_run``;
    network: ``network_forward``, ``network_output``, ``network_propagate``,
    ``network_apply``, ``network_learn``, ``network_run``, ``layer_views``;
    learner (fused tick): ``learner_tick``, ``learner_tick_vec``,
    ``learner_run``, ``learner_check``, ``learner_status``.

Status codes (``OK``, ``ERR_*``) live in ``rtcldl.kernels.layout``.
"""
# Before any kernel is called (numba loads caches lazily, on first call).
from pathlib import Path as _Path

from . import _cachestamp, layout
from ._jit import FASTMATH, INTRINSICS, kernel
from .activations import activate, activate_derivative
from .dense import (
    backprop_deltas,
    backprop_update,
    backprop_update_c,
    bias_update,
    dense_forward,
    dense_update,
    local_deltas,
    local_update,
    output_deltas,
)
from .filterbank import (
    bank_check,
    bank_output,
    bank_run,
    bank_step,
    delay_bank_step,
    sos_bank_step,
)
from .learn import network_learn, network_learn_stored, network_run
from .learner import (
    learner_check,
    learner_clear_status,
    learner_parts,
    learner_run,
    learner_status,
    learner_tick,
    learner_tick_vec,
    sos_filter_step,
)
from .network import (
    layer_input,
    layer_views,
    network_apply,
    network_error,
    network_forward,
    network_output,
    network_propagate,
)

try:
    _cache_dir = learner_tick._cache._cache_path  # numba internals: best effort
except AttributeError:  # pragma: no cover - a numba without this attribute
    _cache_dir = None
_cachestamp.refresh(_Path(__file__).parent, _cache_dir,
                    extra="intrinsics=" + ",".join(sorted(INTRINSICS)))
del _Path, _cache_dir

ACTIVATIONS = {
    "tanh": layout.ACT_TANH,
    "sigmoid_centered": layout.ACT_SIGMOID_CENTERED,
    "linear": layout.ACT_LINEAR,
    "relu": layout.ACT_RELU,
}
PROPAGATIONS = {"backprop": layout.PROP_BACKPROP, "local": layout.PROP_LOCAL}

__all__ = [
    "FASTMATH", "kernel", "layout", "ACTIVATIONS", "PROPAGATIONS",
    "activate", "activate_derivative",
    "dense_forward", "output_deltas", "backprop_deltas", "local_deltas", "dense_update",
    "bias_update", "backprop_update", "backprop_update_c", "local_update",
    "sos_bank_step", "delay_bank_step", "bank_check", "bank_step", "bank_output", "bank_run",
    "layer_views", "layer_input", "network_forward", "network_output", "network_error",
    "network_propagate", "network_apply", "network_learn", "network_learn_stored",
    "network_run",
    "sos_filter_step", "learner_parts", "learner_check", "learner_status",
    "learner_clear_status", "learner_tick", "learner_tick_vec", "learner_run",
]
