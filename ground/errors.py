"""The one error tree of rig, drivers, estimator and simulators, at the ground so every package may
import it (drivers and estimator never import rig).

The class says what failed and so how a command ends: `BadInput` (anything the user gave: a
setting, a protocol, a log, an output path) exits 2 with nothing moved; `DeviceError` (a stage, a
camera, a controller) and any other `RigError` exit 1; an exception outside this tree is a bug of
rig's and exits 1 with a pointer to the traceback. Nothing matches on message text."""
from __future__ import annotations


class RigError(Exception):
    """The root: every exception rig defines derives from it."""


class BadInput(RigError, ValueError):
    """Something the user gave is wrong (arguments, settings, a protocol script, a log, an output).
    A ValueError too, so callers that validate with `except ValueError` keep working."""


class SettingError(BadInput):
    """A setting of an estimator or a tracker: an unknown name or a value out of its rule."""


class UnknownSetting(SettingError):
    """A setting name the estimator or tracker does not know (callers add what else it could be)."""


class DeviceError(RigError, RuntimeError):
    """A device did not do what it was told: a stage, a camera, a controller or its link."""


__all__ = ["RigError", "BadInput", "SettingError", "UnknownSetting", "DeviceError"]
