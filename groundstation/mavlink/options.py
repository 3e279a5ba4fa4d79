"""What a flight is given: its options (everything ``gs upload`` can set) and where each vehicle is.

``resolve_links`` turns a plan and the ``--connect``/``--sysid``/``--autopilot-ports``/
``--instance-base``/``--host`` options into one ``VehicleLink`` per plan vehicle (DESIGN.md's
ports: PX4 SITL instance n on UDP 14540 + n, ArduPilot SITL instance n on TCP 5760 + 10 n).
"""

from __future__ import annotations

import socket
from dataclasses import dataclass

from groundstation.endpoints import parse_url
from groundstation.errors import InputError
from groundstation.trajectory import Plan


@dataclass
class FlightOptions:
    """Everything ``gs upload`` can set; units in the names."""

    rate_hz: float = 20.0
    on_finish: str = "land"  # "hold" | "land"
    abort: str = "land"  # "hold" | "land": what the others do after braking
    link_timeout_s: float = 1.5
    max_tracking_error_m: float = 1.5
    heartbeat_timeout_s: float = 10.0
    ready_timeout_s: float = 90.0
    takeoff_timeout_s: float = 60.0
    land_timeout_s: float = 60.0
    ground_tolerance_m: float = 1.0  # preflight: horizontal distance from below the plan start
    start_tolerance_m: float = 0.3  # in the air: distance from the plan start before the start
    start_lead_s: float = 3.0  # the common start time is this far ahead
    settle_s: float = 1.0  # hold at the goals this long before measuring the goal error
    min_battery_pct: float = 20.0
    dry_run: bool = False
    #: Decoded positions (and WGS-84 fixes) in the recording, per vehicle (the raw frames are
    #: all recorded): this rate, but at most ``position_record_budget_hz`` for the whole fleet
    #: (a decoded position is three JSON messages, ~70 us to write: 100 vehicles get 2.5 Hz).
    position_record_hz: float = 10.0
    position_record_budget_hz: float = 250.0
    status: str = "auto"  # "auto" | "live" | "lines" | "off"
    realtime: bool = False  # the I/O thread at a real-time priority (Linux, CAP_SYS_NICE)
    #: Backstops set in preflight (backstops.py, docs/flying.md): a geofence around the plan's box
    #: plus ``fence_margin_m`` (``--no-fence``: none), the ground-station-loss failsafe after
    #: ``gcs_timeout_s``, both with ``failsafe_action`` ("auto" picks land or rtl from the plan's
    #: geometry); ``keep_vehicle_params`` only reads and reports the vehicles' own values.
    fence: bool = True
    fence_margin_m: float = 2.0
    failsafe_action: str = "auto"  # "auto" | "land" | "rtl"
    gcs_timeout_s: float = 5.0
    keep_vehicle_params: bool = False

    def record_period_s(self, fleet_size: int) -> float:
        """Time between two decoded positions (or fixes) of one vehicle in the recording."""
        return 1.0 / min(self.position_record_hz, self.position_record_budget_hz / max(1, fleet_size))


@dataclass(frozen=True)
class VehicleLink:
    """Where to reach one plan vehicle: a connection URL and the system id it answers with."""

    vehicle_id: str
    url: str
    system_id: int


def px4_default_url(instance: int, host: str = "127.0.0.1") -> str:
    """PX4 SITL (and ``gs sim --autopilot px4``): instance i sends to UDP 14540 + i."""
    return f"udpin:{host}:{14540 + instance}"


def ardupilot_default_url(instance: int, host: str = "127.0.0.1") -> str:
    """ArduPilot SITL (and ``gs sim --autopilot ardupilot``): instance i serves TCP 5760 + 10 i."""
    return f"tcp:{host}:{5760 + 10 * instance}"


def _tcp_listening(url: str, timeout_s: float = 0.2) -> bool:
    ep = parse_url(url)
    try:
        with socket.create_connection((ep.host, ep.port), timeout=timeout_s):
            return True
    except OSError:
        return False


def resolve_links(
    plan: Plan,
    connect: dict[str, str] | None = None,
    system_ids: dict[str, int] | None = None,
    autopilot_ports: str = "auto",
    instance_base: int = 0,
    host: str = "127.0.0.1",
) -> list[VehicleLink]:
    """Each plan vehicle's URL and system id.

    URL: ``connect[id]`` (``--connect ID=URL``), else the mission vehicle's ``connection``, else
    the loopback default for instance ``instance_base + i`` on ``host`` (``--host``): PX4's
    ``udpin:HOST:14540+n`` or ArduPilot's ``tcp:HOST:5760+10n``; with ``autopilot_ports="auto"`` the ArduPilot TCP port
    is used when something listens on it, else the PX4 UDP port. System id: ``system_ids[id]``,
    else ``n + 1`` (both SITLs' convention).
    """
    connect = dict(connect or {})
    system_ids = dict(system_ids or {})
    unknown = sorted((set(connect) | set(system_ids)) - set(plan.ids))
    if unknown:
        raise InputError(f"--connect/--sysid: no vehicle {unknown[0]!r} in the plan (vehicles: {', '.join(plan.ids)})")
    if autopilot_ports not in ("auto", "px4", "ardupilot"):
        raise InputError(f"--autopilot-ports: expected auto, px4 or ardupilot, got {autopilot_ports!r}")
    mission_vehicles = {v.id: v for v in getattr(plan.mission, "vehicles", ())}
    out = []
    for i, vid in enumerate(plan.ids):
        n = instance_base + i
        url = connect.get(vid) or getattr(mission_vehicles.get(vid), "connection", None)
        if not url:
            px4_url, ardupilot_url = px4_default_url(n, host), ardupilot_default_url(n, host)
            if autopilot_ports == "px4":
                url = px4_url
            elif autopilot_ports == "ardupilot":
                url = ardupilot_url
            else:
                url = ardupilot_url if _tcp_listening(ardupilot_url) else px4_url
        parse_url(url)  # validate now: exit 2 with the URL named
        sysid = int(system_ids.get(vid, n + 1))
        if not 1 <= sysid <= 254:
            raise InputError(f"--sysid {vid}={sysid}: a system id is 1..254")
        out.append(VehicleLink(vid, url, sysid))
    pairs = [(link.url, link.system_id) for link in out]
    for j, pair in enumerate(pairs):
        if pairs.index(pair) != j:
            raise InputError(
                f"vehicles {out[pairs.index(pair)].vehicle_id} and {out[j].vehicle_id} "
                f"both use system id {pair[1]} on {pair[0]}"
            )
    return out
