"""Experiment descriptions, under the name protocol scripts import (the code: rig.run.protocol)."""
from rig.run.protocol import Capture, EstimatorSpec, LoadedProtocol, Protocol, ProtocolError, load_protocol

__all__ = ["Capture", "EstimatorSpec", "LoadedProtocol", "Protocol", "ProtocolError", "load_protocol"]
