"""Adding an estimator is one module plus one line in the registry: the CLI, the compare line-up,
the knob sweep and the derived settings pick it up from there."""
from __future__ import annotations

import sys
import types

import numpy as np
import pytest

from estimator import registry
from ground.registry import Entry
from estimator.base import BaseEstimator
from estimator.fdls import FiniteDifference


class HalfDifference(FiniteDifference):
    """A throwaway estimator: finite differences, halved, with a knob and a derived gain."""

    name = "half"
    DEFAULTS = {**FiniteDifference.DEFAULTS, "M": 1.0, "scale": 0.5}
    KNOB = ("scale", (0.25, 0.5))
    DERIVED = {"M": "gain"}

    def _step(self, dt, flat):
        flags = super()._step(dt, flat)
        self._out = self._out * float(self.settings["scale"])
        return flags


@pytest.fixture
def half(monkeypatch):
    module = types.ModuleType("throwaway_estimator")
    module.HalfDifference = HalfDifference
    monkeypatch.setitem(sys.modules, "throwaway_estimator", module)
    monkeypatch.setitem(registry.ESTIMATORS, "half", Entry("throwaway_estimator", "HalfDifference", extra={"lineup": ("half",)}))
    return "half"


def test_one_registry_line_makes_an_estimator_known_everywhere(half):
    from rig.cli.offline import add_commands  # noqa: F401  (the parser builds from the table)
    from rig.core.estimator_config import fill_gain

    assert isinstance(registry.make_estimator(half, "translation"), BaseEstimator)
    assert registry.default_lineup().endswith(",half")
    assert registry.knob(half) == ("scale", (0.25, 0.5))
    assert fill_gain(half, {}, speed=100.0)["M"] == 150.0  # derived like the SMO's gain


def test_an_unknown_estimator_names_the_known_ones():
    with pytest.raises(ValueError, match="unknown estimator 'nope' \\(known: smo, stsmo, kalman, fdls\\)"):
        registry.make_estimator("nope", "translation")


def test_the_table_lists_names_without_loading_the_compiled_kernels():
    import subprocess

    code = ("import sys, estimator.registry as r; r.default_lineup(); "
            "print('numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_the_throwaway_estimator_estimates(half):
    est = registry.make_estimator(half, "translation")
    t = np.arange(10) / 30.0
    out = [est.update(float(ti), np.array([[12.0 * ti, 0.0]])) for ti in t][-1]
    assert out.params["b1"] == pytest.approx(6.0)
