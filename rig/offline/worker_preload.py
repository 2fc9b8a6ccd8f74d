"""Imported once by the process pool's fork server (rig.offline.executors.LocalPool), never by hand.

Everything a worker needs is loaded here, before the server forks: the analysis modules, the
image decoders and the estimators' compiled kernels (numba loads them from its cache on first
call, ~0.3 s). Every worker then starts warm, which is most of a pool's start-up on short logs.
"""
from __future__ import annotations

import signal

signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle: no traceback from the server
signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # started blocked (executors); a pending one is dropped

import numpy as np  # noqa: E402

import rig.offline.analysis  # noqa: F401,E402  (imported for the workers)
import rig.offline.batch  # noqa: F401,E402
from estimator.registry import ESTIMATORS, make_estimator  # noqa: E402

_POINTS = np.array([[10.0, 0.0], [-5.0, 8.0], [3.0, -7.0]])
for _name in ESTIMATORS:
    _estimator = make_estimator(_name, "affine")
    for _k in range(3):
        _estimator.update(_k / 30.0, _POINTS + 0.1 * _k)
