"""PI GCS driver: a NanoCube on an E-727 over serial or TCP (`pi:/dev/ttyUSB0`, `pi:socket://HOST:PORT`).

gcs: the GCS client layer (framing, typed errors, parsing); profile: pure checks and timing;
stage: PIStage, the drivers.interfaces.Stage implementation.
"""
from drivers.pi_gcs.gcs import GCSClient, GCSError, GCSLimitError, GCSProtocolError, GCSTimeout
from drivers.pi_gcs.stage import PIStage

__all__ = ["PIStage", "GCSClient", "GCSError", "GCSLimitError", "GCSProtocolError", "GCSTimeout"]
