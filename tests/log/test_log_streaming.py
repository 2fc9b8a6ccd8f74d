"""Reading streams: memory stays at about one chunk however many frames the log holds."""
import tracemalloc


from drivers.interfaces import Frame
from tests.helpers.log_frames import noisy_image
from rig.log.reader import LogReader
from rig.log.writer import Recorder

N = 2000


def test_frames_stream_in_bounded_memory(tmp_path):
    path = tmp_path / "long.mcap"
    pool = [noisy_image(i) for i in range(8)]
    with Recorder(path) as rec:
        for i in range(N):
            rec.image(Frame(pool[i % 8], t=i / 30, seq=i))
    total = N * pool[0].nbytes  # 154 MB of pixels

    with LogReader(path) as log:
        tracemalloc.start()
        try:
            count, checksum = 0, 0
            for frame in log.frames():
                assert frame.seq == count
                checksum += int(frame.image[::37, ::41].sum())
                count += 1
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
    assert count == N
    assert checksum == sum(int(pool[i % 8][::37, ::41].sum()) for i in range(N))
    # one 1 MiB chunk compressed + decompressed + its parsed records, not the 154 MB of frames
    assert peak < 8e6, f"peak {peak / 1e6:.1f} MB while streaming {total / 1e6:.0f} MB"
