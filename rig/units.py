"""Micrometre helpers, under the name protocol scripts import (the code: rig.core.units)."""
from rig.core.units import UM, um, um_s

__all__ = ["UM", "um", "um_s"]
