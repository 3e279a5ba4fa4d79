"""``gs replay --to URL``: re-send the recorded rx frames of every vehicle in real time (times
``speed``) to a MAVLink URL, like a tlog replay, so QGroundControl or MAVProxy can watch."""

from __future__ import annotations

import time

from groundstation.errors import InputError
from groundstation.recording import Flight


def resend(flight: Flight, url: str, speed: float = 1.0, progress=None) -> int:
    """Re-send every recorded rx frame (all vehicles, in recorded order) to ``url`` in real time
    divided by ``speed``. Returns how many frames were sent."""
    from groundstation.mavlink.link import Link

    if speed <= 0:
        raise InputError(f"--speed must be > 0, got {speed}")
    frames = sorted((t, data) for per in flight.mavlink.values() for t, data in per.get("rx", []))
    if not frames:
        return 0
    try:
        link = Link(url)
    except ConnectionError as e:
        raise InputError(f"--to {url}: {e}") from None
    if link.endpoint.scheme == "udpin":
        link.close()
        raise InputError(f"--to {url}: replay sends, so use udpout:HOST:PORT or tcp:HOST:PORT")
    sent = 0
    t_first = frames[0][0]
    wall0 = time.monotonic()
    last_report = wall0
    try:
        for t_ns, data in frames:
            due = wall0 + (t_ns - t_first) / 1e9 / speed
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if link.send_bytes(data):
                sent += 1
            link.read()  # drain whatever the viewer sends back
            if progress is not None and time.monotonic() - last_report > 2.0:
                last_report = time.monotonic()
                progress(f"replayed {sent}/{len(frames)} frames ({(t_ns - t_first) / 1e9:.1f} s)")
    finally:
        link.close()
    return sent
