"""Building a Network's flat ``(state, layout)`` arrays and its initial weights."""
from __future__ import annotations

import numpy as np

from .kernels import ACTIVATIONS, layout as L

INITS = ("uniform", "uniform_symmetric", "normal", "ones", "zeros")


def build_layout(n_inputs: int, sizes: list[int], acts: list[int], bias: bool,
                 propagation: int) -> np.ndarray:
    """Offsets of every array of the network inside its state vector."""
    nl = len(sizes)
    lay = np.zeros(L.NET_HDR + nl * L.LAYER_REC, dtype=np.int64)
    off = L.NS_LEN
    lay[L.NET_NLAYERS] = nl
    lay[L.NET_NIN] = n_inputs
    lay[L.NET_PROP] = propagation
    lay[L.NET_NOUT] = sizes[-1]
    lay[L.NET_OFF_INPUT] = off
    off += n_inputs
    lay[L.NET_OFF_ERR] = off
    off += sizes[-1]
    m = n_inputs
    for l, n in enumerate(sizes):
        r = L.NET_HDR + l * L.LAYER_REC
        lay[r + L.LAY_N] = n
        lay[r + L.LAY_M] = m
        lay[r + L.LAY_ACT] = acts[l]
        lay[r + L.LAY_BIAS] = 1 if bias else 0
        for key, length in ((L.LAY_OFF_W, n * m), (L.LAY_OFF_B, n), (L.LAY_OFF_S, n),
                            (L.LAY_OFF_Y, n), (L.LAY_OFF_D, n), (L.LAY_OFF_PAR, L.PAR_LEN)):
            lay[r + key] = off
            off += length
        m = n
    lay[L.NET_SIZE] = off
    return lay


def layer_slices(lay: np.ndarray, state: np.ndarray, l: int) -> dict[str, np.ndarray]:
    """NumPy views of layer ``l``: W, b, s, y, d and par."""
    r = L.NET_HDR + l * L.LAYER_REC
    n, m = int(lay[r + L.LAY_N]), int(lay[r + L.LAY_M])

    def at(key, length):
        o = int(lay[r + key])
        return state[o:o + length]

    return {"W": at(L.LAY_OFF_W, n * m).reshape(n, m), "b": at(L.LAY_OFF_B, n),
            "s": at(L.LAY_OFF_S, n), "y": at(L.LAY_OFF_Y, n), "d": at(L.LAY_OFF_D, n),
            "par": at(L.LAY_OFF_PAR, L.PAR_LEN)}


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
