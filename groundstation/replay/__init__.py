"""``gs replay``: what a recorded flight did, measured against the plan it flew.

``analysis`` compares the flown tracks with the plan (``analyse_flight``, ``ReplayReport``),
``plot`` draws planned against flown (``--plot``), ``resend`` re-sends the recorded frames to a
MAVLink URL (``--to``), ``live`` plays the recording into a live Foxglove view (``--live``);
``replay_command`` is the command itself.
"""

from __future__ import annotations

from groundstation.errors import InputError
from groundstation.replay.analysis import ReplayReport, analyse_flight, flown_tracks, replay_file
from groundstation.replay.plot import plot_flight
from groundstation.replay.resend import resend

__all__ = ["ReplayReport", "analyse_flight", "flown_tracks", "plot_flight", "replay_command", "replay_file", "resend"]


def replay_command(
    flight_file: str,
    as_json: bool = False,
    plot_file: str | None = None,
    to_url: str | None = None,
    speed: float = 1.0,
    live: str | None = None,
) -> int:
    """``gs replay``: summary on stdout (text or JSON), optional plot, re-send and live view. Exit 0."""
    import json
    import sys

    server = None
    if live is not None:
        from groundstation.recording.live import parse_live

        live_at = parse_live(live)  # a bad value fails before the file is read
        if not speed > 0:
            raise InputError(f"--speed: expected a factor > 0, got {speed}")
    flight, report = replay_file(flight_file)
    if live is not None:
        from groundstation.replay.live import open_live

        server = open_live(live_at, flight)
    if flight.recovered:
        print(
            f"[gs] {flight_file}: recovered {flight.bytes_read} of {flight.bytes_total} bytes "
            f"({flight.message_count} messages)" + (f": {flight.damage}" if flight.damage else ""),
            file=sys.stderr,
        )
    if plot_file:
        try:
            plot_flight(flight, report, plot_file)
        except OSError as e:
            raise InputError(f"{plot_file}: cannot write: {e.strerror or e}") from None
        print(f"[gs] wrote {plot_file}", file=sys.stderr)
    print(json.dumps(report.to_json(), indent=2) if as_json else report.format(), flush=True)
    if to_url:
        n = resend(flight, to_url, speed, progress=lambda s: print(f"[gs] {s}", file=sys.stderr, flush=True))
        print(f"[gs] re-sent {n} frames to {to_url}", file=sys.stderr)
    if server is not None:
        from groundstation.replay.live import play_live

        try:
            n = play_live(flight, server, speed, progress=lambda s: print(f"[gs] {s}", file=sys.stderr, flush=True))
        finally:
            server.close()
        print(f"[gs] played {n} messages into the live view", file=sys.stderr)
    return 0
