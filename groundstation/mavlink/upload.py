"""``gs upload``: read a plan file, find the vehicles, fly it (``flight.fly``), print the report."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

from groundstation.errors import FlightAborted, InputError
from groundstation.mavlink.flight import fly
from groundstation.mavlink.options import FlightOptions, resolve_links
from groundstation.mavlink.recorder_process import RecorderProcess


def parse_assignments(values: Iterable[str] | None, option: str, convert: Callable[[str], Any] = str) -> dict:
    """``["uav1=udpin:...", ...]`` -> ``{"uav1": "udpin:..."}`` (``InputError`` names the option)."""
    out = {}
    for text in values or ():
        vid, sep, value = str(text).partition("=")
        if not sep or not vid.strip() or not value.strip():
            raise InputError(f"{option} {text!r}: expected ID=VALUE, e.g. {option} uav1=udpin:127.0.0.1:14540")
        try:
            out[vid.strip()] = convert(value.strip())
        except ValueError:
            raise InputError(f"{option} {text!r}: bad value {value!r}") from None
    return out


def upload_command(
    plan_file: str,
    *,
    connect: Iterable[str] = (),
    sysid: Iterable[str] = (),
    autopilot_ports: str = "auto",
    instance_base: int = 0,
    host: str = "127.0.0.1",
    record: str | None = None,
    live: str | None = None,
    backend: str = "pymavlink",
    signing_key_file: str | None = None,
    as_json: bool = False,
    options: FlightOptions | None = None,
) -> int:
    """``gs upload``: fly a plan file; print the report on stdout. Exit 0, or raise (exit 2/4).
    ``live``: ``HOST:PORT`` of a live Foxglove view, served from the recorder process."""
    import json
    import sys

    from groundstation.recording import read_plan_mcap

    opt = options or FlightOptions()
    if opt.rate_hz <= 0 or opt.rate_hz > 100:
        raise InputError(f"--rate: expected 0 < rate <= 100 Hz, got {opt.rate_hz}")
    for name in ("on_finish", "abort"):
        if getattr(opt, name) not in ("hold", "land"):
            raise InputError(f"--{name.replace('_', '-')}: expected hold or land, got {getattr(opt, name)!r}")
    plan = read_plan_mcap(plan_file)
    links = resolve_links(
        plan,
        parse_assignments(connect, "--connect"),
        parse_assignments(sysid, "--sysid", int),
        autopilot_ports,
        instance_base,
        host,
    )
    key = None
    if signing_key_file is not None:
        from groundstation.signing_key import load_signing_key

        key = load_signing_key(signing_key_file)
    live_at = None
    if live is not None:
        from groundstation.recording.live import parse_live

        live_at = parse_live(live)
    recorder = RecorderProcess(record, plan, live=live_at) if record or live_at else None
    if recorder is not None and recorder.live_url:
        print(f"[gs] live view on {recorder.live_url} (Foxglove: open connection, Foxglove WebSocket)", file=sys.stderr)
    report = None
    try:
        if backend == "mavsdk":
            from groundstation.mavlink.mavsdk_backend import fly_mavsdk

            report = fly_mavsdk(plan, links, opt, recorder=recorder, signing_key=key)
        elif backend == "pymavlink":
            report = fly(plan, links, opt, recorder=recorder, signing_key=key)
        else:
            raise InputError(f"--backend: expected pymavlink or mavsdk, got {backend!r}")
    except FlightAborted as e:
        report = getattr(e, "report", None)
        raise
    finally:
        if recorder is not None:
            recorder.close()
        if report is not None:
            print(json.dumps(report.to_json(), indent=2) if as_json else report.format(), flush=True)
    return 0
