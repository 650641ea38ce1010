"""Building a Network's flat ``(state, layout)`` arrays and its initial weights."""
from __future__ import annotations

import numpy as np

from .kernels import ACTIVATIONS, layout as L

INITS = ("uniform", "uniform_symmetric", "normal", "ones", "zeros")


def build_layout(n_inputs: int, sizes: list[int], acts: list[int], bias: bool,
                 propagation: int) -> np.ndarray:
    """A network's int64 layout: the ``NET`` record, then one ``LAYER`` record per layer."""
    header = {"n_layers": len(sizes), "n_inputs": n_inputs, "n_outputs": sizes[-1],
              "propagation": propagation, "size": 0}
    head, off = L.NET.build(header, 0)
    records = [head]
    for n, m, act in zip(sizes, [n_inputs] + sizes[:-1], acts):
        rec, off = L.LAYER.build({"n": n, "m": m, "act": act, "bias": int(bias)}, off)
        records.append(rec)
    layout = np.concatenate(records)
    layout[L.NET_SIZE] = off
    return layout


def net_views(layout: np.ndarray, state: np.ndarray) -> tuple[dict, list[dict]]:
    """NumPy views of a network's header fields and of each layer's (``W, b, s, y, d, par``)."""
    layers = [L.LAYER.views(L.layer_record(layout, l), state)
              for l in range(int(layout[L.NET_NLAYERS]))]
    return L.NET.views(layout[:L.NET_HDR], state), layers


def initial_weights(rng: np.random.Generator, init: str, scales: list, shapes: list) -> list:
    """Draw each layer's weights in layer order (so a seed fixes them all)."""
    out = []
    for (n, m), scale in zip(shapes, scales):
        if scale is None:
            scale = 1.0 if init == "ones" else 1.0 / np.sqrt(m)
        if init == "uniform":
            W = rng.uniform(0.0, scale, size=(n, m))
        elif init == "uniform_symmetric":
            W = rng.uniform(-scale, scale, size=(n, m))
        elif init == "normal":
            W = rng.normal(0.0, scale, size=(n, m))
        elif init == "ones":
            W = np.full((n, m), float(scale))
        else:
            W = np.zeros((n, m))
        out.append(W)
    return out


def activation_code(name: str, argname: str) -> int:
    if not isinstance(name, str):
        raise TypeError(f"{argname} must be an activation name (str), got {type(name).__name__}")
    if name not in ACTIVATIONS:
        raise ValueError(f"{argname}: unknown activation {name!r}; choose from {sorted(ACTIVATIONS)}")
    return ACTIVATIONS[name]
