"""Network: a dense feed-forward net that learns from a closed-loop error.

Layers ``l = 0..L``, weights ``W^l`` of shape ``(n_l, n_{l-1})``, optional bias
``b^l``, activation ``f_l`` and input gain ``g_l``::

    Lambda^-1 = u,   s^l = g_l (W^l Lambda^{l-1}) + b^l,   Lambda^l = f_l(s^l),   y = Lambda^L

Learning from the closed-loop error ``e`` (a scalar is broadcast to every
output; an ``(n_out,)`` array gives one error per output)::

    delta^L_k = e_k f_L'(s^L_k)
    delta^l_j = f_l'(s^l_j) sum_k W^{l+1}_kj delta^{l+1}_k          ("backprop")
    delta^l_j = f_l'(s^l_j) e_bar sum_k W^{l+1}_kj                   ("local")
    W^l += eta_l delta^l (outer) Lambda^{l-1},   b^l += eta_b delta^l

``e_bar`` is the mean of the output errors.  The sign is ``+``: an update
moves the output in the direction of ``e``.  The gains ``g_l`` scale the
forward pass only, not the update (as in the reference implementation).
"""
from __future__ import annotations

import os
from typing import Any, Sequence

import numpy as np

from . import kernels as _k
from ._checks import as_error, as_float, as_float_array, as_int, per_layer
from ._io import load_npz, require, save_npz
from ._netlayout import INITS, activation_code, build_layout, initial_weights, net_views
from .errors import DivergenceError
from .kernels import PROPAGATIONS, layout as L

__all__ = ["Network"]


def _opt_scale(v, name):
    if v is None:
        return None
    v = as_float(v, name)
    if v < 0.0:  # 0 is allowed: a layer that starts at zero
        raise ValueError(f"{name} must be >= 0 (or None for 1/sqrt(fan_in)), got {v}")
    return v


class Network:
    """Feed-forward network with closed-loop error back-propagation.

    Parameters
    ----------
    n_inputs : int
        Length of the input vector ``u``.
    layer_sizes : sequence of int
        Neurons per layer, the last being the output layer.
    activation : str or sequence of str
        ``"tanh"``, ``"sigmoid_centered"`` (``1/(1+e^-s) - 0.5``), ``"linear"``
        or ``"relu"``; one name for every layer or one per layer.
    learning_rate : float or sequence of float
        ``eta_l``, one value or one per layer.
    seed : int or None
        Seed of this network's own ``numpy.random.Generator``.
    init : str
        ``"uniform"`` (U[0, scale], the reference library's choice),
        ``"uniform_symmetric"`` (U[-scale, scale]), ``"normal"`` (N(0, scale^2)),
        ``"ones"`` (every weight = scale) or ``"zeros"``.
    init_scale : float, sequence of float or None
        The scale of ``init``; None means ``1/sqrt(fan_in)`` per layer (1 for ``"ones"``).
    bias : bool
        Give every layer a bias (initialised to 0).
    bias_learning_rate : float
        ``eta_b``; 0 keeps biases fixed.
    input_gains : float, sequence of float or None
        ``g_l``; one value for every layer or one per layer; None means 1.
    propagation : str
        ``"backprop"`` or ``"local"``.
    """

    def __init__(self, n_inputs: int, layer_sizes: Sequence[int], activation: Any = "tanh",
                 learning_rate: Any = 1e-2, seed: int | None = None, init: str = "uniform",
                 init_scale: Any = None, bias: bool = False, bias_learning_rate: float = 0.0,
                 input_gains: Any = None, propagation: str = "backprop"):
        n_inputs = as_int(n_inputs, "n_inputs", 1)
        if isinstance(layer_sizes, (str, bytes)) or not hasattr(layer_sizes, "__len__"):
            raise TypeError("layer_sizes must be a sequence of ints")
        sizes = [as_int(n, f"layer_sizes[{i}]", 1) for i, n in enumerate(layer_sizes)]
        if not sizes:
            raise ValueError("layer_sizes must name at least one layer")
        n_layers = len(sizes)
        acts = per_layer(activation, n_layers, "activation", activation_code)
        etas = per_layer(learning_rate, n_layers, "learning_rate", as_float)
        gains = per_layer(1.0 if input_gains is None else input_gains, n_layers, "input_gains", as_float)
        scales = per_layer(init_scale, n_layers, "init_scale", _opt_scale)
        if not isinstance(init, str):
            raise TypeError(f"init must be a str, got {type(init).__name__}")
        if init not in INITS:
            raise ValueError(f"init: unknown scheme {init!r}; choose from {list(INITS)}")
        if not isinstance(propagation, str):
            raise TypeError(f"propagation must be a str, got {type(propagation).__name__}")
        if propagation not in PROPAGATIONS:
            raise ValueError(f"propagation: unknown mode {propagation!r}; choose from {list(PROPAGATIONS)}")
        if not isinstance(bias, (bool, np.bool_)):
            raise TypeError(f"bias must be a bool, got {type(bias).__name__}")
        eta_b = as_float(bias_learning_rate, "bias_learning_rate")
        if seed is not None:
            seed = as_int(seed, "seed", 0)

        self._config = {"n_inputs": n_inputs, "layer_sizes": sizes, "activation":
                        [self._act_name(a) for a in acts], "learning_rate": etas, "seed": seed,
                        "init": init, "init_scale": scales, "bias": bool(bias),
                        "bias_learning_rate": eta_b, "input_gains": gains,
                        "propagation": propagation}
        self._rng = np.random.default_rng(seed)
        self._layout = build_layout(n_inputs, sizes, acts, bool(bias), PROPAGATIONS[propagation])
        self._owner = None
        self._bind(np.zeros(int(self._layout[L.NET_SIZE])))
        shapes = [(n, m) for n, m in zip(sizes, [n_inputs] + sizes[:-1])]
        W0 = initial_weights(self._rng, init, scales, shapes)
        for l, layer in enumerate(self._layers):
            layer["W"][:] = W0[l]
            layer["par"][[L.PAR_ETA, L.PAR_ETA_B, L.PAR_GAIN]] = [etas[l], eta_b if bias else 0.0,
                                                                 gains[l]]
        self._refresh_bounds()
        self._W_init = [w.copy() for w in W0]

    @staticmethod
    def _act_name(code: int) -> str:
        return next(k for k, v in _k.ACTIVATIONS.items() if v == code)

    def _bind(self, state: np.ndarray) -> None:
        """Point this network at ``state`` (its own array, or a slice of a learner's)."""
        self._state = state
        head, self._layers = net_views(self._layout, state)
        self._scalars, self._input, self._err = head["scalars"], head["input"], head["error"]

    def _refresh_bounds(self) -> None:
        for layer in self._layers:
            layer["par"][L.PAR_WBOUND] = max(np.max(np.abs(layer["W"])), np.max(np.abs(layer["b"])))

    # -- shape ------------------------------------------------------------------
    @property
    def n_inputs(self) -> int:
        return int(self._layout[L.NET_NIN])

    @property
    def n_outputs(self) -> int:
        return int(self._layout[L.NET_NOUT])

    @property
    def n_layers(self) -> int:
        return int(self._layout[L.NET_NLAYERS])

    @property
    def layer_sizes(self) -> list[int]:
        return list(self._config["layer_sizes"])

    @property
    def activations(self) -> list[str]:
        """Activation name of each layer."""
        return list(self._config["activation"])

    @property
    def propagation(self) -> str:
        return self._config["propagation"]

    @property
    def updates(self) -> int:
        """Number of weight updates applied so far."""
        return int(self._scalars[L.NS_UPDATES])

    @property
    def kernel_args(self) -> tuple[np.ndarray, np.ndarray]:
        """``(state, layout)`` for ``rtcldl.kernels.network_*``."""
        return self._state, self._layout

    # -- learning rates ------------------------------------------------------
    @property
    def learning_rate(self) -> list[float]:
        """``eta_l`` of each layer; assign one value or one per layer."""
        return [float(layer["par"][L.PAR_ETA]) for layer in self._layers]

    @learning_rate.setter
    def learning_rate(self, value: Any) -> None:
        etas = per_layer(value, self.n_layers, "learning_rate", as_float)
        for layer, eta in zip(self._layers, etas):
            layer["par"][L.PAR_ETA] = eta
        self._config["learning_rate"] = etas

    # -- computation -----------------------------------------------------------
    def forward(self, u: Any) -> np.ndarray:
        """Run the forward pass on ``u`` (shape ``(n_inputs,)``); return ``y`` (a copy)."""
        u = as_float_array(u, "u", shape=(self.n_inputs,))
        st = _k.network_forward(self._state, self._layout, u)
        if st == L.ERR_OUTPUT_NONFINITE:
            raise DivergenceError("network output is not finite", None, self.updates)
        return self._layers[-1]["y"].copy()

    def learn(self, error: Any) -> None:
        """Back-propagate the closed-loop ``error`` through the last forward pass and update.

        ``error`` is a scalar or a length-1 array (broadcast to every output),
        or an ``(n_out,)`` array or list (one error per output).  Raises ``DivergenceError`` (weights
        unchanged) if the update would make a weight non-finite.
        """
        e = as_error(error, self.n_outputs)
        if self._scalars[L.NS_HAS_FORWARD] == 0.0:
            raise RuntimeError("learn() needs a forward pass first: call forward(u)")
        st = _k.network_learn(self._state, self._layout, e)
        if st >= L.ERR_DIVERGED:
            layer = st - L.ERR_DIVERGED
            raise DivergenceError(f"weight update of layer {layer} would make weights non-finite "
                                  f"(update {self.updates}); weights left unchanged", layer,
                                  self.updates)
        if st != L.OK:  # pragma: no cover - inputs are checked above
            raise RuntimeError(f"network_learn returned status {st}")

    def reset(self) -> None:
        """Forget the last forward pass and the deltas; the weights stay."""
        self._scalars[L.NS_HAS_FORWARD] = 0.0
        self._input[:] = 0.0
        self._err[:] = 0.0
        for layer in self._layers:
            for key in ("s", "y", "d"):
                layer[key][:] = 0.0

    # -- inspection and state ---------------------------------------------------
    @property
    def weights(self) -> list[np.ndarray]:
        """Copies of ``W^l``, shape ``(n_l, n_{l-1})``."""
        return [layer["W"].copy() for layer in self._layers]

    @property
    def biases(self) -> list[np.ndarray]:
        """Copies of ``b^l``."""
        return [layer["b"].copy() for layer in self._layers]

    @property
    def initial_weights(self) -> list[np.ndarray]:
        """Copies of the weights drawn at construction (or last ``set_weights(..., as_initial=True)``)."""
        return [w.copy() for w in self._W_init]

    @property
    def internal_errors(self) -> list[np.ndarray]:
        """Copies of each layer's ``delta`` from the last learn."""
        return [layer["d"].copy() for layer in self._layers]

    @property
    def layer_outputs(self) -> list[np.ndarray]:
        """Copies of each layer's ``Lambda^l`` from the last forward pass."""
        return [layer["y"].copy() for layer in self._layers]

    @property
    def pre_activations(self) -> list[np.ndarray]:
        """Copies of each layer's ``s^l`` from the last forward pass."""
        return [layer["s"].copy() for layer in self._layers]

    def _check_list(self, values: Any, name: str, key: str) -> list[np.ndarray]:
        if not isinstance(values, (list, tuple)) or len(values) != self.n_layers:
            raise ValueError(f"{name} must be a list of {self.n_layers} arrays (one per layer)")
        return [as_float_array(v, f"{name}[{l}]", shape=layer[key].shape)
                for l, (v, layer) in enumerate(zip(values, self._layers))]

    def set_weights(self, weights: Sequence[Any], as_initial: bool = False) -> None:
        """Replace every ``W^l``; all are checked before any is written."""
        checked = self._check_list(weights, "weights", "W")
        for layer, w in zip(self._layers, checked):
            layer["W"][:] = w
        self._refresh_bounds()
        if as_initial:
            self._W_init = [w.copy() for w in checked]

    def set_biases(self, biases: Sequence[Any]) -> None:
        """Replace every ``b^l``; all are checked before any is written."""
        if not self._config["bias"]:
            raise ValueError("biases: this network was built with bias=False")
        checked = self._check_list(biases, "biases", "b")
        for layer, b in zip(self._layers, checked):
            layer["b"][:] = b
        self._refresh_bounds()

    def weight_distance(self) -> np.ndarray:
        """Per layer ``||W - W_init|| / ||W_init||`` (Frobenius norms).

        A layer whose initial weights are all zero reports the absolute
        distance ``||W - W_init||`` instead.
        """
        out = np.empty(self.n_layers)
        for l, (layer, w0) in enumerate(zip(self._layers, self._W_init)):
            dist = np.linalg.norm(layer["W"] - w0)
            n0 = np.linalg.norm(w0)
            out[l] = dist / n0 if n0 > 0 else dist
        return out

    # -- persistence -----------------------------------------------------------
    def _to_arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        arrays = {f"{prefix}state": self._state.copy()}
        for l, w in enumerate(self._W_init):
            arrays[f"{prefix}W_init_{l}"] = w
        return arrays

    def _load_arrays(self, arrays: dict, prefix: str, path: Any) -> None:
        state = require(arrays, f"{prefix}state", self._state.shape, path)
        w_init = [require(arrays, f"{prefix}W_init_{l}", layer["W"].shape, path)
                  for l, layer in enumerate(self._layers)]
        self._state[:] = state
        self._W_init = [w.astype(np.float64) for w in w_init]

    def save(self, path: str | os.PathLike) -> None:
        """Write configuration and all state to a versioned ``.npz`` (atomically)."""
        save_npz(path, "Network", self._config, self._to_arrays())

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Network":
        """Read a file written by ``save``; behaviour continues bit for bit."""
        config, arrays = load_npz(path, "Network")
        net = cls._from_config(config, path)
        net._load_arrays(arrays, "", path)
        return net

    @classmethod
    def _from_config(cls, config: dict, path: Any = None) -> "Network":
        try:
            kw = dict(config)
            kw["init"] = "zeros"  # the weights come from the file, skip the draw
            net = cls(**kw)
        except (TypeError, ValueError, KeyError) as exc:
            raise ValueError(f"{path}: invalid network configuration: {exc}") from None
        net._config["init"] = config["init"]
        return net

    def __repr__(self) -> str:
        return (f"Network(n_inputs={self.n_inputs}, layer_sizes={self.layer_sizes}, "
                f"activation={self.activations}, propagation={self.propagation!r})")
