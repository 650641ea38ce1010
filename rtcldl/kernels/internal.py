"""The internal tier of ``rtcldl.kernels``: helpers the library's own objects use.

They are kernels like the public ones, but their names and signatures may
change between releases; user code should use the public tier
(``rtcldl.kernels.__all__``).  They stay importable from ``rtcldl.kernels``.
"""
from ._jit import INTRINSICS
from .filterbank import bank_check
from .learner import learner_clear_status, learner_step, learner_step_borrowed, learner_step_vec
from .netapi import layer_input, network_error
from .network import network_learn_stored
from .primitives import backprop_update_c

__all__ = ["INTRINSICS", "backprop_update_c", "bank_check", "network_learn_stored",
           "learner_clear_status", "learner_step", "learner_step_borrowed", "learner_step_vec",
           "layer_input", "network_error"]
