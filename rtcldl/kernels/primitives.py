"""The arithmetic: primitives on plain arrays (arrays in, arrays out).

What a tick computes of one dense layer -- its forward pass, deltas and weight update, and
the fused kernels that do two of those in one pass over ``W`` -- on the arrays that the
accessors (``layout.py``) cut out of the state.  The leaves below: the activations ``f``, ``f'``
(``activations.py``) and the biquad recursions of the filter bank and the error filter
(``biquads.py``).  The walks over the layers are in ``network.py``, the sequence of a tick in
``learner.py``.  Public, so that a user's ``@njit`` code can assemble other topologies.
"""
from __future__ import annotations

from ._intrinsics import VECTOR, WIDTH, sfma, vfma, vload_full, vsplat, vstore_full
from ._jit import kernel
from .activations import activate_all, activate_derivative


@kernel(strict=True)
def _times(a: float, b: float) -> float:
    """``a * b``, never regrouped with the factors of ``b``.

    ``d * f'(s)`` with ``f'`` a product (``(0.5 + y)(0.5 - y)``) is a product of three;
    under ``reassoc`` LLVM regrouped it where ``activate_derivative`` was inlined and not
    where it was called, and whether it is inlined depends on which kernels came from
    numba's cache: a fresh compile and a cached one gave different last bits.  This one
    multiply is compiled strict (no fastmath flag), which LLVM keeps when it inlines it."""
    return a * b


# --- one dense layer ---------------------------------------------------------------------
@kernel
def dense_forward(W, b, use_bias, gain, act, x, s, y):
    """``s = gain * (W @ x) + b``; ``y = f_act(s)``.

    Rows go four at a time: a single dot product of a short row (the robot
    net's 11 inputs) is one chain of dependent additions, latency-bound;
    four independent chains fill the pipeline (measured ~2x on 11x11).

    Parameters
    ----------
    W : (n, m) float64
        Weights.
    b : (n,) float64
        Bias (read only if ``use_bias``).
    use_bias : bool
        Add ``b``.
    gain : float
        Input gain ``g``.
    act : int
        Activation code.
    x : (m,) float64
        Input.
    s, y : (n,) float64
        Written: pre-activations and activations.
    """
    n, m = W.shape
    j = 0
    while j + 4 <= n:
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        a3 = 0.0
        for i in range(m):
            xi = x[i]
            a0 += W[j, i] * xi
            a1 += W[j + 1, i] * xi
            a2 += W[j + 2, i] * xi
            a3 += W[j + 3, i] * xi
        s[j] = gain * a0
        s[j + 1] = gain * a1
        s[j + 2] = gain * a2
        s[j + 3] = gain * a3
        j += 4
    while j < n:
        acc = 0.0
        for i in range(m):
            acc += W[j, i] * x[i]
        s[j] = gain * acc
        j += 1
    if use_bias:
        for k in range(n):
            s[k] += b[k]
    activate_all(act, s, y)


@kernel
def dense_update_forward(W, x_old, d, eta, b, use_bias, gain, act, x, s, y):
    """``dense_update(W, x_old, d, eta)`` then ``dense_forward(W, b, ..., x, s, y)`` in one
    pass over ``W``: each weight is updated, stored and multiplied while in a register.

    The weights come out as ``dense_update``'s, bit for bit; ``s`` is the same sum of the
    same products, rounded as ``dense_forward`` rounds (in the order LLVM vectorises the
    loop).  The tick uses it for layer 0, whose update has no deltas below to wait for.

    Parameters
    ----------
    W : (n, m) float64
        Weights, updated in place.
    x_old : (m,) float64
        The input of the last forward pass (the update's).
    d : (n,) float64
        The deltas.
    eta : float
        Learning rate.
    b, use_bias, gain, act, x, s, y
        As ``dense_forward``, ``x`` being the new input.
    """
    n, m = W.shape
    j = 0
    while j + 4 <= n:
        c0 = eta * d[j]
        c1 = eta * d[j + 1]
        c2 = eta * d[j + 2]
        c3 = eta * d[j + 3]
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        a3 = 0.0
        for i in range(m):
            xo = x_old[i]
            xi = x[i]
            w0 = W[j, i] + c0 * xo
            w1 = W[j + 1, i] + c1 * xo
            w2 = W[j + 2, i] + c2 * xo
            w3 = W[j + 3, i] + c3 * xo
            W[j, i] = w0
            W[j + 1, i] = w1
            W[j + 2, i] = w2
            W[j + 3, i] = w3
            a0 += w0 * xi
            a1 += w1 * xi
            a2 += w2 * xi
            a3 += w3 * xi
        s[j] = gain * a0
        s[j + 1] = gain * a1
        s[j + 2] = gain * a2
        s[j + 3] = gain * a3
        j += 4
    while j < n:
        c = eta * d[j]
        acc = 0.0
        for i in range(m):
            w = W[j, i] + c * x_old[i]
            W[j, i] = w
            acc += w * x[i]
        s[j] = gain * acc
        j += 1
    if use_bias:
        for k in range(n):
            s[k] += b[k]
    activate_all(act, s, y)


@kernel
def output_deltas(e, act, s, y, d):
    """Output layer: ``d_k = e_k * f'(s_k)``.

    Parameters
    ----------
    e : (1,) or (n,) float64
        Error; length 1 is broadcast to every output.
    act : int
        Activation code.
    s, y : (n,) float64
        Pre-activations and activations of the last forward pass.
    d : (n,) float64
        Written: the deltas.
    """
    broadcast = e.shape[0] == 1
    for k in range(d.shape[0]):
        ek = e[0] if broadcast else e[k]
        d[k] = _times(ek, activate_derivative(act, s[k], y[k]))


@kernel
def backprop_deltas(W_next, d_next, act, s, y, d):
    """Hidden layer, back-propagation: ``d_j = f'(s_j) * sum_k W_next[k, j] d_next[k]``.

    Parameters
    ----------
    W_next : (n_next, n) float64
        Weights of the layer above.
    d_next : (n_next,) float64
        Deltas of the layer above.
    act : int
        Activation code of this layer.
    s, y : (n,) float64
        This layer's pre-activations and activations.
    d : (n,) float64
        Written: this layer's deltas.
    """
    n_next, n = W_next.shape
    for j in range(n):
        d[j] = 0.0
    # Row-major walk over W_next keeps the inner loop contiguous.
    for k in range(n_next):
        dk = d_next[k]
        for j in range(n):
            d[j] += W_next[k, j] * dk
    for j in range(n):
        d[j] = _times(d[j], activate_derivative(act, s[j], y[j]))


@kernel
def local_deltas(W_next, e_global, act, s, y, d):
    """Hidden layer, "local" mode: ``d_j = f'(s_j) * e_global * sum_k W_next[k, j]``.

    Parameters
    ----------
    W_next : (n_next, n) float64
        Weights of the layer above.
    e_global : float
        The global error (the mean of the output errors).
    act : int
        Activation code of this layer.
    s, y : (n,) float64
        This layer's pre-activations and activations.
    d : (n,) float64
        Written: this layer's deltas.
    """
    n_next, n = W_next.shape
    for j in range(n):
        d[j] = 0.0
    for k in range(n_next):
        for j in range(n):
            d[j] += W_next[k, j]
    for j in range(n):
        d[j] = _times(_times(d[j], e_global), activate_derivative(act, s[j], y[j]))


@kernel
def dense_update(W, x, d, eta):
    """``W += eta * outer(d, x)`` in place.

    Parameters
    ----------
    W : (n, m) float64
        Weights, updated in place.
    x : (m,) float64
        The layer's input of the last forward pass.
    d : (n,) float64
        The layer's deltas.
    eta : float
        Learning rate.
    """
    n, m = W.shape
    for j in range(n):
        c = eta * d[j]
        for i in range(m):
            W[j, i] += c * x[i]


@kernel
def bias_update(b, d, eta_b):
    """``b += eta_b * d`` in place.

    Parameters
    ----------
    b : (n,) float64
        Bias, updated in place.
    d : (n,) float64
        The layer's deltas.
    eta_b : float
        Bias learning rate.
    """
    for j in range(b.shape[0]):
        b[j] += eta_b * d[j]


@kernel
def backprop_update(W, x, d_next, eta, act, s, y, d):
    """``backprop_deltas`` and ``dense_update`` of ``W`` in one pass over ``W``.

    ``d`` (the deltas of the layer below) is computed from ``W`` *before* its
    update, element by element, so the result equals running the two kernels
    one after the other, bit for bit.  Any array layout.

    Parameters
    ----------
    W : (n_next, n) float64
        Weights of the layer above, updated in place.
    x : (n,) float64
        That layer's input (this layer's ``y``).
    d_next : (n_next,) float64
        Deltas of the layer above.
    eta : float
        Its learning rate.
    act : int
        Activation code of this layer.
    s, y : (n,) float64
        This layer's pre-activations and activations.
    d : (n,) float64
        Written: this layer's deltas.
    """
    n_next, n = W.shape
    for j in range(n):
        d[j] = 0.0
    for k in range(n_next):
        dk = d_next[k]
        c = eta * dk
        for j in range(n):
            w = W[k, j]
            d[j] += w * dk
            W[k, j] = w + c * x[j]
    for j in range(n):
        d[j] = _times(d[j], activate_derivative(act, s[j], y[j]))


if VECTOR:
    @kernel
    def backprop_update_c(W, x, d_next, eta, act, s, y, d):
        """``backprop_update`` for C-contiguous arrays, eight columns at a time (the network
        kernels use this one).  Each lane does the same multiply-adds in the same order as
        ``backprop_update`` (``w * d_k + acc`` and ``c * x_j + w``, one rounding each, as LLVM
        contracts the scalar loop), so both give the same numbers (tested).

        Full blocks of eight columns use unmasked loads and stores; the last ``n mod 8``
        columns run as scalars, a column at a time with its delta in a register (masked
        stores cost more than that whole tail, see ``_intrinsics``; so did a block of eight
        overlapping the previous one, blended so as to store the overlap unchanged: 89 ns
        against 66 ns on 11 x 11, the overlap's loads waiting on the previous stores).  The tail's
        multiply-adds are ``sfma``, the lanes' own operation: written as ``acc += w * d_k``,
        ``reassoc`` let LLVM regroup the sum over ``k`` or hoist ``eta x_j``, depending on
        where the kernel was inlined -- different bits between a fresh compile and the
        cache (found by ``tests/test_kernels_learn.py``)."""
        n_next, n = W.shape
        jb = 0
        while jb + WIDTH <= n:
            xv = vload_full(x, jb)
            acc = vsplat(0.0)
            for k in range(n_next):
                dk = d_next[k]
                w = vload_full(W, k * n + jb)
                acc = vfma(w, vsplat(dk), acc)
                vstore_full(W, k * n + jb, vfma(xv, vsplat(eta * dk), w))
            vstore_full(d, jb, acc)
            jb += WIDTH
        for j in range(jb, n):
            xj = x[j]
            acc = 0.0
            for k in range(n_next):
                dk = d_next[k]
                w = W[k, j]
                acc = sfma(w, dk, acc)
                W[k, j] = sfma(xj, eta * dk, w)
            d[j] = acc
        for j in range(n):
            d[j] = _times(d[j], activate_derivative(act, s[j], y[j]))
else:
    @kernel
    def backprop_update_c(W, x, d_next, eta, act, s, y, d):
        """``backprop_update`` (``RTCLDL_SIMD=0``: the scalar twin of the eight-lane kernel)."""
        backprop_update(W, x, d_next, eta, act, s, y, d)


@kernel
def local_update(W, x, d_next, eta, e_global, act, s, y, d):
    """``local_deltas`` and ``dense_update`` of ``W`` in one pass over ``W``.

    Parameters
    ----------
    W : (n_next, n) float64
        Weights of the layer above, updated in place.
    x : (n,) float64
        That layer's input (this layer's ``y``).
    d_next : (n_next,) float64
        Deltas of the layer above.
    eta : float
        Its learning rate.
    e_global : float
        The global error (the mean of the output errors).
    act : int
        Activation code of this layer.
    s, y : (n,) float64
        This layer's pre-activations and activations.
    d : (n,) float64
        Written: this layer's deltas.
    """
    n_next, n = W.shape
    for j in range(n):
        d[j] = 0.0
    for k in range(n_next):
        c = eta * d_next[k]
        for j in range(n):
            w = W[k, j]
            d[j] += w
            W[k, j] = w + c * x[j]
    for j in range(n):
        d[j] = _times(_times(d[j], e_global), activate_derivative(act, s[j], y[j]))
