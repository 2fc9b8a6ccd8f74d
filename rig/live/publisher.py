"""From the log's message stream to the live server, off the experiment's thread.

offer() is what the recorder (or a replay) calls for every message as it is logged: on the
caller's thread it only decides whether the message is wanted (a client is there; an image is due
under --live-fps) and appends it to a bounded deque, which drops its oldest when full. A sender
thread drains the deques: it passes messages through with their logged bytes, builds the richer
/camera/annotations (rig.live.overlay) for the frames whose image went out, and publishes
/rig/quality. offer() never blocks and never raises, and nothing it touches is shared with the
log, so the live view can lose messages, never a logged frame. What the server's clients have
not read is kept within its queue budget (rig.live.server): messages held back by it are counted
(images as thinned, the rest as dropped). The sender counts its overruns (rig.core.host): cycles
that end over SEND_DEADLINE after the frame that woke it, and those the host starved.
"""
from __future__ import annotations

import json
import sys
import threading
import time
from collections import deque

from rig.core.host import Overruns, RunQueueWait
from rig.log import topics
from rig.live import overlay
from rig.live.quality import QUALITY, Quality
from rig.live.server import LATCHED, LiveServer
from rig.core.jsonable import json_bytes

QUEUE = 2048  # messages waiting for the sender thread
IMAGE_QUEUE = 4  # images waiting (each up to a frame's size)
QUALITY_PERIOD = 0.5  # s of wall time between /rig/quality messages
POLL = 0.02  # s the sender waits at most for a frame to finish while a client is there
IDLE_POLL = 0.1  # s the same with no client: it only keeps the quality figures then
SEND_DEADLINE = 0.1  # s from a frame's last message to its messages sent: later is an overrun

# decoded by the sender for the overlay and the quality figures, wanted even with no client there
_SCORED = frozenset({topics.FEATURES.name, topics.ESTIMATE.name, topics.EXPECTED.name})
_COMMAND = topics.STAGE_COMMAND.name
# wanted with no client there too: the command for the overlay, the camera (sent once) for later clients
_KEPT = frozenset({_COMMAND}) | LATCHED
# the last message of a frame in the runner's order: the sender wakes on it, so it works while the
# frame loop waits for the next frame instead of taking the interpreter lock from it mid-frame
_FRAME_DONE = topics.EXPECTED.name


class LivePublisher:
    """Feeds one LiveServer. scene=None passes the logged /camera/annotations through unchanged
    (a log without calibration); with a scene they are replaced by the overlay. The scene is
    given here or, when it is known only after the server must be listening, by use_scene().

    max_image_rate: images per s of wall time sent live (0: every frame)."""

    def __init__(self, server: LiveServer, scene: overlay.Scene | None = None, *, max_image_rate: float = 30.0):
        self.server = server
        self._scene = scene
        self._rate = float(max_image_rate)
        self._tokens = 1.0
        self._last_image = time.monotonic()
        self._messages: deque = deque(maxlen=QUEUE)
        self._images: deque = deque(maxlen=IMAGE_QUEUE)
        self._image_times: deque[int] = deque(maxlen=64)  # log_ns of the frames whose image was offered
        self.dropped = 0  # messages a full deque pushed out
        self.thinned = 0  # images not sent (--live-fps, no one watching them, the queue budget or the client cap)
        self.overruns = Overruns(SEND_DEADLINE)
        self._woken_at = 0.0  # monotonic time of the last frame's end, which woke the sender
        self.quality = Quality()
        self._command: dict | None = None
        self._features: tuple[int, dict] | None = None
        self._last_ns = 0
        self._reset = False
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._failed: str | None = None
        self._thread = threading.Thread(target=self._send_loop, name="live-sender", daemon=True)
        self._thread.start()

    # -- the caller's side (the frame loop) -----------------------------------------------------

    def use_scene(self, scene: overlay.Scene | None) -> None:
        """Draw the overlay of this scene from now on (None: pass logged annotations through)."""
        self._scene = scene

    def offer(self, topic: str, log_ns: int, data: bytes, sequence: int = 0) -> None:
        """Take one logged message. Cheap, never blocks, never raises."""
        try:
            if topic == topics.IMAGE.name:
                if not self._image_due() or not self.server.subscribed(topic) or self.server.over_cap:
                    self.thinned += 1
                    return
                self._image_times.append(log_ns)
                if len(self._images) == IMAGE_QUEUE:
                    self.dropped += 1
                self._images.append((topic, log_ns, data))
                return
            if topic not in _SCORED and topic not in _KEPT and not self.server.clients:
                return
            if len(self._messages) == QUEUE:
                self.dropped += 1
            self._messages.append((topic, log_ns, data))
            if topic == _FRAME_DONE:
                self._woken_at = time.monotonic()
                self._wake.set()
        except Exception:  # the experiment goes on whatever the live view does
            pass

    def _image_due(self) -> bool:
        """A token bucket at max_image_rate holding up to two images, so frames coming at that
        very rate with some jitter all go out, and faster ones are thinned to it."""
        if self._rate <= 0:
            return True
        now = time.monotonic()
        self._tokens = min(2.0, self._tokens + (now - self._last_image) * self._rate)
        self._last_image = now
        if self._tokens < 1.0:
            return False
        self._tokens -= 1.0
        return True

    def reset(self) -> None:
        """Start the quality figures afresh (a replay's next loop)."""
        self._messages.clear()
        self._images.clear()
        self._reset = True

    def close(self, timeout: float = 2.0) -> None:
        """Send what is queued (for up to timeout s), then stop the thread and the server."""
        deadline = time.monotonic() + timeout
        self._wake.set()
        while (self._messages or self._images) and time.monotonic() < deadline and self._thread.is_alive():
            time.sleep(POLL)
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout)
        self.server.close()
        if self._failed:
            print(f"rig: live view stopped early: {self._failed}", file=sys.stderr)

    # -- the sender thread ----------------------------------------------------------------------

    def _send_loop(self) -> None:
        next_quality = time.monotonic()
        waiting = RunQueueWait()  # this thread's time waiting for a CPU
        self.overruns.counts.measured = waiting.available
        try:
            while not self._stop.is_set():
                timeout = POLL if self.server.clients else IDLE_POLL
                asleep, waited = time.monotonic(), waiting.read()
                woken = self._wake.wait(timeout)
                self._wake.clear()
                due = self._woken_at if woken else asleep + timeout  # when this cycle should have begun
                if self._reset:
                    self._reset = False
                    self.quality.reset()
                    self._command = self._features = None
                self.server.tell()
                self.server.publish_latched()
                while self._images or self._messages:
                    if self._images:
                        topic, log_ns, data = self._images.popleft()
                        if not self.server.publish(topic, data, log_ns):
                            self.thinned += 1
                    for _ in range(64):  # a batch, then look at the images again
                        if not self._messages:
                            break
                        self._handle(*self._messages.popleft())
                now = time.monotonic()
                if now >= next_quality:
                    next_quality = now + QUALITY_PERIOD
                    self._publish_quality()
                self.overruns.cycle(time.monotonic() - max(due, asleep), waiting.read() - waited)
        except Exception as error:  # a bug here must not take the run down: say so once, at the end
            self._failed = f"{type(error).__name__}: {error}"
        finally:
            waiting.close()

    def _handle(self, topic: str, log_ns: int, data: bytes) -> None:
        self._last_ns = log_ns
        if topic == topics.ANNOTATIONS.name and self._scene is not None:
            return  # the overlay replaces the logged marks
        if topic == _COMMAND:
            if self._scene is not None:
                self._command = json.loads(data)
        elif topic in _SCORED:
            payload = json.loads(data)
            if topic == topics.FEATURES.name:
                self.quality.features(payload)
                self._features = (log_ns, payload)
            elif topic == topics.ESTIMATE.name:
                self.quality.estimate(payload)
                self._annotate(payload)
            else:
                self.quality.expected(payload)
        if not self.server.publish(topic, data, log_ns):
            self.dropped += 1

    def _annotate(self, estimate: dict) -> None:
        """The overlay for the frame of this estimate, if its image went out and someone watches."""
        if self._scene is None or self._features is None or not self.server.subscribed(topics.ANNOTATIONS.name):
            return
        log_ns, features = self._features
        if features.get("seq") != estimate.get("seq") or log_ns not in self._image_times:
            return
        data = overlay.build(self._scene, log_ns, float(features.get("t", 0.0)), features, estimate, self._command)
        self.server.publish(topics.ANNOTATIONS.name, data, log_ns)

    def _publish_quality(self) -> None:
        if self.quality.t is None or not self.server.subscribed(QUALITY.name):
            return
        payload = self.quality.payload(live_dropped=self.dropped, images_thinned=self.thinned,
                                       clients=self.server.clients)
        self.server.publish(QUALITY.name, json_bytes(payload), self._last_ns)
