import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))  # for `import log_frames`

from drivers.interfaces import Frame  # noqa: E402
from log_frames import noisy_image  # noqa: E402


@pytest.fixture
def make_frame():
    """make_frame(seq, t=seq/30, device_t=None, width=, height=, channels=) -> Frame."""
    def make(seq: int, t: float | None = None, device_t: float | None = None, **kw) -> Frame:
        return Frame(image=noisy_image(seq, **kw), t=seq / 30 if t is None else t, seq=seq,
                     device_t=device_t, encoding="rgb8" if kw.get("channels", 1) == 3 else "mono8")
    return make
