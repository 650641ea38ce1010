"""The two paper networks the benchmark times, and how to build them.

Both nets use ``tanh`` on every layer, back-propagation, no bias and a
uniform symmetric start: the same learner for every peer, so that the peers
compute the same tick (DESIGN.md section 4 gives the paper's set-ups; the
robot preset itself runs ``propagation="local"``, which costs the same).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import rtcldl


@dataclass(frozen=True)
class NetSpec:
    """A filter bank (``channels`` x ``filters``) and the layers after it."""

    name: str
    channels: int
    filters: int
    min_period: float
    max_period: float
    layers: tuple[int, ...]
    output_weights: tuple[float, ...]

    @property
    def n_inputs(self) -> int:
        return self.channels * self.filters

    @property
    def label(self) -> str:
        hidden = self.layers[:-1]
        if len(hidden) > 2 and len(set(hidden)) == 1:
            body = f"{len(hidden)} x {hidden[0]} -> {self.layers[-1]}"
        else:
            body = str(list(self.layers))
        return f"{self.channels}x{self.filters} = {self.n_inputs} -> {body}"

    @property
    def weights(self) -> list[tuple[int, int]]:
        """``(n_out, n_in)`` of every layer."""
        sizes = [self.n_inputs, *self.layers]
        return list(zip(sizes[1:], sizes[:-1]))


NETS: dict[str, NetSpec] = {
    "simulation": NetSpec("simulation", 8, 5, 3, 10, (12, 6, 1), (1.0,)),
    "robot": NetSpec("robot", 48, 5, 5, 10, (11,) * 11 + (3,), (1.0, 3.0, 5.0)),
}

LEARNING_RATE = 1e-3


def make(spec: NetSpec, seed: int = 0) -> rtcldl.ClosedLoopLearner:
    """A fresh learner for ``spec`` (every call with the same seed is the same learner)."""
    bank = rtcldl.FilterBank(spec.channels, spec.filters, spec.min_period, spec.max_period, q=0.51)
    net = rtcldl.Network(bank.n_outputs, list(spec.layers), activation="tanh",
                         learning_rate=LEARNING_RATE, seed=seed, init="uniform_symmetric")
    return rtcldl.ClosedLoopLearner(bank, net, output_weights=list(spec.output_weights))


def signals(spec: NetSpec, ticks: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Predictors ``(ticks, channels)`` and errors ``(ticks,)``: small noise, as in a loop."""
    rng = np.random.default_rng(seed)
    return 0.1 * rng.normal(size=(ticks, spec.channels)), 0.01 * rng.normal(size=ticks)


def flops_per_tick(spec: NetSpec) -> int:
    """Floating-point operations of one tick (multiply and add counted separately).

    Filter bank: 9 per biquad (transposed direct form II with ``b1 = b2 = 0``
    still multiplies them: 5 multiplies, 4 adds).  Forward: 2 per weight.
    Learning: 2 per weight for the update ``W += (eta * delta) x`` and 2 per
    weight above layer 0 for ``W^T delta``; the per-neuron terms (activation,
    its derivative, ``eta * delta``) are left out, so the floor is a lower bound.
    """
    w = [o * i for o, i in spec.weights]
    return 9 * spec.n_inputs + 2 * sum(w) + 2 * sum(w) + 2 * sum(w[1:])
