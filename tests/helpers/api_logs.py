"""Logs for the API tests: a short run on the simulated rig, small synthetic rig logs written with
the Recorder (no camera needed, many in a second), and a foreign Foxglove log."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.timestamp_pb2 import Timestamp
from mcap_protobuf.writer import Writer as ProtobufWriter

from drivers.interfaces import Frame
from rig.log.writer import Recorder
from tests.helpers import ROOT

SPEED_PROTOCOL = ROOT / "protocols" / "nanocube_translation_speed.py"


def synthetic_log(path: Path, *, speed_px_s: float = 8.0, user: dict | None = None, params: dict | None = None,
                  frames: int = 60, wall_start: float = 1.8e9, noise: float = 0.01, seed: int = 0,
                  verdict: dict | None = None, protocol: str = "synthetic") -> Path:
    """A rig-shaped log of a constant b1 = speed_px_s for `frames` frames at 30 fps, with the
    metadata records a run writes (profile start at 0.2 s) and two tiny images."""
    rng = np.random.default_rng(seed)
    with Recorder(path, time_offset=wall_start) as rec:
        rec.metadata("rig", {"version": "test"})
        rec.metadata("protocol", {"name": protocol, "duration_s": frames / 30.0, "transient_s": 0.1,
                                  "segments": [["move", 0.0, frames / 30.0]]})
        rec.metadata("estimator", {"name": "smo", "model": "translation", "settings": {}, "features": {}})
        rec.metadata("run", {"profile_start_s": 0.2})
        if params:
            rec.metadata("params", params)
        if user:
            rec.metadata("user", user)
        if verdict is not None:
            rec.metadata("verdict", verdict)
        for k in range(frames):
            t = 0.2 + k / 30.0
            if k < 2:
                rec.image(Frame(image=np.zeros((16, 16), np.uint8), t=t, seq=k))
            b1 = speed_px_s + noise * rng.standard_normal()
            rec.estimate(t, k, "translation", "smo", {"b1": b1, "b2": 0.0}, ("warming_up",) if k < 3 else ())
            rec.expected(t, k, {"b1": speed_px_s, "b2": 0.0})
    return path


def foreign_log(path: Path, frames: int = 40) -> Path:
    """A Foxglove RawImage log (no rig metadata): a dark square moving right at 20 px/s."""
    t0 = 1_700_000_000_000_000_000
    with open(path, "wb") as f, ProtobufWriter(f) as writer:
        for k in range(frames):
            stamp = t0 + round(k / 20.0 * 1e9)
            image = np.full((60, 80), 200, np.uint8)
            x = 20 + int(round(k))  # 1 px per frame at 20 fps
            image[25:35, x:x + 10] = 20
            writer.write_message("/cam", RawImage(timestamp=Timestamp(seconds=stamp // 10**9, nanos=stamp % 10**9),
                                                  frame_id="cam", width=80, height=60, encoding="mono8", step=80,
                                                  data=image.tobytes()), log_time=stamp, publish_time=stamp)
    return path
