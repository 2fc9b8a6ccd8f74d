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


def pytest_terminal_summary(terminalreporter):
    """The time and peak RSS each hostile-log probe measured (tests/log/hostile.py)."""
    from hostile import MEASURED

    if MEASURED:
        terminalreporter.write_line("hostile logs: seconds, peak RSS MB (child process)")
        for case, (seconds, mb) in sorted(MEASURED.items()):
            terminalreporter.write_line(f"  {case:<40} {seconds:6.2f} s {mb:7.0f} MB")
