"""The kernel tests also pass interpreted (``NUMBA_DISABLE_JIT=1``, what coverage tools see).

The full check is ``NUMBA_DISABLE_JIT=1 pytest tests/test_kernels_*.py``; this test runs a
representative subset in a subprocess so that the normal suite (and CI) checks it too.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numba
import pytest

HERE = Path(__file__).resolve().parent

SUBSET = [
    "test_kernels_primitives.py::test_activate_matches_naive",
    "test_kernels_primitives.py::test_dense_forward",
    "test_kernels_primitives.py::test_backprop_and_local_deltas",
    "test_kernels_primitives.py::test_sos_bank_step_500_ticks",
    "test_kernels_primitives.py::test_delay_bank_step",
    "test_kernels_primitives.py::test_primitives_from_user_njit",
    "test_kernels_network.py::test_forward_and_learn_500_ticks_vs_naive",
    "test_kernels_network.py::test_refused_kernel_calls_leave_state_untouched",
    "test_kernels_network.py::test_divergence_element_check_refuses_an_overflowing_update",
    "test_kernels_network.py::test_running_weight_bound",
    "test_kernels_network.py::test_network_kernels_from_user_njit",
    "test_kernels_learner.py::test_learner_run_equals_repeated_ticks_bit_for_bit",
    "test_kernels_learner.py::test_refused_ticks_write_nothing",
    "test_kernels_learner.py::test_divergence_status_and_error_filter_not_committed",
    "test_kernels_learner.py::test_learner_kernels_from_user_njit",
]


@pytest.mark.skipif(numba.config.DISABLE_JIT, reason="already running with NUMBA_DISABLE_JIT=1")
def test_kernel_tests_pass_with_jit_disabled():
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:warnings",
           *[str(HERE / t) for t in SUBSET]]
    proc = subprocess.run(cmd, cwd=HERE.parent, env=env, capture_output=True, text=True,
                          timeout=600)  # CPU ~20 s; wall time on a loaded 2-core machine is far more
    tail = proc.stdout[-3000:] + proc.stderr[-2000:]
    assert proc.returncode == 0, tail
    assert re.search(r"\b\d+ passed", proc.stdout), tail
    assert not re.search(r"\b\d+ (failed|error)", proc.stdout), tail
