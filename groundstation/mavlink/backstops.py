"""Vehicle-side backstops, set in preflight: a geofence and the ground-station-loss failsafe.

If ``gs upload`` dies, every safety decision left is the vehicle's own. So before anything is
armed, each vehicle is given (and everything is read back):

- **a geofence**: the box holding every planned position plus ``--fence-margin``, uploaded with
  the MAVLink mission protocol (https://mavlink.io/en/services/mission.html, mission type
  MAV_MISSION_TYPE_FENCE: MISSION_COUNT, then MISSION_REQUEST_INT answered with
  MISSION_ITEM_INT per item, closed by the vehicle's MISSION_ACK) as one inclusion polygon of
  MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION items (param1 = vertex count, x/y = lat/lon degE7,
  MAV_FRAME_GLOBAL, https://mavlink.io/en/services/geofence.html), downloaded again
  (MISSION_REQUEST_LIST) and compared; its ceiling and its breach action are parameters;
- **the failsafe** after the ground station falls silent, land or RTL (``autopilots``: which
  parameters, which values, per dialect).

Parameters use the parameter protocol (https://mavlink.io/en/services/parameter.html):
PARAM_REQUEST_READ answered by PARAM_VALUE, PARAM_SET answered by PARAM_VALUE with the value the
vehicle now holds (the read-back; re-sent until it shows the value). INT32 values travel as their
bit pattern on PX4 (PARAM_ENCODE_BYTEWISE) and cast to float on ArduPilot (PARAM_ENCODE_C_CAST).
The vehicle's own values (and its own fence) are kept and put back after a normal landing
(``restore``); with ``--keep-vehicle-params`` nothing is set, only read and reported; with
``--no-fence`` no fence is uploaded. What each vehicle will do is printed and recorded (a
``backstops`` event per vehicle).
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from groundstation.errors import FlightAborted
from groundstation.geo import enu_to_geodetic
from groundstation.mavlink.preflight import choose_failsafe_action
from groundstation.mavlink.report import Check
from groundstation.mavlink.telemetry import VehicleState
from groundstation.mavlink.transport import Transport
from groundstation.wire import mavlink2 as M

if TYPE_CHECKING:
    from groundstation.mavlink.fleet import Fleet

FENCE = M.MAV_MISSION_TYPE_FENCE
#: One fence item as uploaded and compared: (command, param1, lat degE7, lon degE7).
Item = tuple[int, float, int, int]


def fence_corners_enu(plan: Any, margin_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) corner of the box around every planned position, ``margin_m`` wider on
    each side (mission ENU, metres)."""
    p = plan.positions_m().reshape(-1, 3)
    return p.min(axis=0) - margin_m, p.max(axis=0) + margin_m


def fence_items(lo: np.ndarray, hi: np.ndarray, origin: Any) -> list[Item]:
    """The box's four corners (counter-clockwise from south-west) as one inclusion polygon."""
    corners = np.array([[lo[0], lo[1], 0.0], [hi[0], lo[1], 0.0], [hi[0], hi[1], 0.0], [lo[0], hi[1], 0.0]])
    lat, lon, _ = enu_to_geodetic(corners, origin)
    return [
        (M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 4.0, int(round(a * 1e7)), int(round(b * 1e7)))
        for a, b in zip(lat, lon)
    ]


def _encoder(name: str, *args: Any) -> Callable[[Any], Any]:
    """``mav.<name>_encode(*args)`` for the link's pymavlink ``mav`` (``Transport.send_message``)."""
    return lambda mav: getattr(mav, f"{name}_encode")(*args)


def _same(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-5, abs_tol=1e-4)


class Backstops:
    """The parameter and fence protocols for one flight's vehicles (see the module docstring).

    Made in the preflight phase with the ``Fleet``; its handlers decode PARAM_VALUE and the
    mission protocol's answers in the I/O thread, the rest runs in the flight thread."""

    def __init__(self, fleet: Fleet):
        self.fleet = fleet
        self.values: dict[tuple[int, str], tuple[float, int, float]] = {}  # (index, name) -> (value, type, t)
        self.uploads: dict[int, list[Item]] = {}  # index -> items being uploaded
        self.acks: dict[int, tuple[int, float]] = {}  # index -> (MAV_MISSION_RESULT, t) for the fence
        self.requested: dict[int, float] = {}  # index -> t of the last MISSION_REQUEST(_INT)
        self.counts: dict[int, int] = {}  # index -> downloaded MISSION_COUNT
        self.items: dict[int, dict[int, Item]] = {}  # index -> seq -> downloaded item
        self.downloading: set[int] = set()  # indices whose fence is being downloaded
        self.restart: set[int] = set()  # ... and whose download the vehicle ended with an error
        self.saved: dict[VehicleState, dict[str, float]] = {}  # the vehicles' own values of what was set
        self.own_fence: dict[VehicleState, list[Item]] = {}
        self.summary: dict[str, dict[str, Any]] = {}
        h = fleet.telemetry.handlers
        h[M.MAVLINK_MSG_ID_PARAM_VALUE] = self._on_param_value
        h[M.MAVLINK_MSG_ID_MISSION_REQUEST_INT] = self._on_mission_request
        h[M.MAVLINK_MSG_ID_MISSION_REQUEST] = self._on_mission_request
        h[M.MAVLINK_MSG_ID_MISSION_ACK] = self._on_mission_ack
        h[M.MAVLINK_MSG_ID_MISSION_COUNT] = self._on_mission_count
        h[M.MAVLINK_MSG_ID_MISSION_ITEM_INT] = self._on_mission_item

    # --- the I/O thread's half ---------------------------------------------------------------
    def _on_param_value(self, v: VehicleState, m: Any, now: float, t_ns: int) -> None:
        name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode(errors="replace")
        value = float(m.param_value)
        if m.param_type == M.MAV_PARAM_TYPE_INT32 and v.autopilot is not None and v.dialect.param_bytewise:
            value = float(struct.unpack("<i", struct.pack("<f", value))[0])
        self.values[(v.index, name.split("\x00", 1)[0])] = (value, int(m.param_type), now)

    def _on_mission_request(self, v: VehicleState, m: Any, now: float, t_ns: int) -> None:
        items = self.uploads.get(v.index)
        if getattr(m, "mission_type", 0) != FENCE or items is None or not 0 <= m.seq < len(items):
            return
        self.requested[v.index] = now
        command, p1, lat, lon = items[m.seq]
        seq = int(m.seq)
        self.fleet.transport.send_message(
            v,
            _encoder(
                "mission_item_int",
                v.system_id,
                v.component_id,
                seq,
                M.MAV_FRAME_GLOBAL,
                command,
                0,
                1,
                p1,
                0,
                0,
                0,
                lat,
                lon,
                0.0,
                FENCE,
            ),
        )

    def _on_mission_ack(self, v: VehicleState, m: Any, now: float, t_ns: int) -> None:
        if getattr(m, "mission_type", 0) == FENCE:
            self.acks[v.index] = (int(m.type), now)
            if v.index in self.downloading and int(m.type) != M.MAV_MISSION_ACCEPTED:
                self.restart.add(v.index)  # the vehicle ended the transfer: start it again

    def _on_mission_count(self, v: VehicleState, m: Any, now: float, t_ns: int) -> None:
        if getattr(m, "mission_type", 0) == FENCE:
            self.counts[v.index] = int(m.count)
            self._request_next(v)

    def _on_mission_item(self, v: VehicleState, m: Any, now: float, t_ns: int) -> None:
        if getattr(m, "mission_type", 0) == FENCE:
            self.items.setdefault(v.index, {})[int(m.seq)] = (int(m.command), float(m.param1), int(m.x), int(m.y))
            self._request_next(v)

    def _next_missing(self, v: VehicleState) -> int | None:
        """The lowest item of ``v``'s fence not downloaded yet (None: none, or no count yet)."""
        got = self.items.get(v.index, {})
        return next((k for k in range(self.counts.get(v.index, 0)) if k not in got), None)

    def _request_next(self, v: VehicleState) -> None:
        """Ask for the next item of a download in progress. One at a time, in order, as the
        mission protocol has it: PX4 ends a transfer with MAV_MISSION_ERROR when asked for an
        item other than the next one or the last one again (seen on PX4 SITL under packet loss)."""
        k = self._next_missing(v) if v.index in self.downloading and v.index not in self.restart else None
        if k is not None:
            self._send(v, _encoder("mission_request_int", v.system_id, v.component_id, k, FENCE))

    # --- the protocols, for many vehicles at once (flight thread) ------------------------------
    def _send(self, v: VehicleState, build: Callable[[Any], Any]) -> bool:
        return self.fleet.transport.send_message(v, build)

    def _until(
        self,
        pending: Callable[[], list[VehicleState]],
        step: Callable[[VehicleState], None],
        timeout_s: float,
        retry_s: float = 0.5,
        answered: Callable[[], int] | None = None,
    ) -> list[VehicleState]:
        """Call ``step(v)`` for every vehicle still ``pending()`` every ``retry_s`` until none is
        (or ``timeout_s``); returns those still pending. ``answered``: how many answers have come
        so far; while it rises the wait goes on, ``timeout_s`` counting from the last new answer
        (a lossy link that answers slowly is not a vehicle that does not answer)."""
        deadline = time.monotonic() + timeout_s
        last = -math.inf
        count = answered() if answered is not None else 0
        while True:
            left = pending()
            now_count = answered() if answered is not None else count
            if now_count > count:
                count, deadline = now_count, time.monotonic() + timeout_s
            if not left or time.monotonic() > deadline:
                return left
            if time.monotonic() - last >= retry_s:
                last = time.monotonic()
                for v in left:
                    step(v)
            self.fleet.pause(0.02)

    def read(
        self, names: Mapping[VehicleState, Sequence[str]], timeout_s: float = 5.0
    ) -> dict[VehicleState, dict[str, float]]:
        """PARAM_REQUEST_READ each name until its PARAM_VALUE arrives (given up ``timeout_s`` after
        the last new one); unknown names are left out."""
        since = time.monotonic()

        def missing(v: VehicleState) -> list[str]:
            return [n for n in names[v] if self.values.get((v.index, n), (0, 0, -math.inf))[2] < since]

        def ask(v: VehicleState) -> None:
            for n in missing(v):
                self._send(v, _encoder("param_request_read", v.system_id, v.component_id, n.encode(), -1))

        def arrived() -> int:
            return sum(len(names[v]) - len(missing(v)) for v in names)

        self._until(lambda: [v for v in names if missing(v)], ask, timeout_s, answered=arrived)
        out = {}
        for v in names:
            miss = set(missing(v))
            out[v] = {n: self.values[(v.index, n)][0] for n in names[v] if n not in miss}
        return out

    def write(
        self, wanted: dict[VehicleState, dict[str, float]], timeout_s: float = 5.0
    ) -> dict[VehicleState, list[str]]:
        """PARAM_SET each value until a PARAM_VALUE shows it; returns the names that did not take."""

        def wrong(v: VehicleState) -> list[str]:
            return [n for n, x in wanted[v].items() if not _same(self.values.get((v.index, n), (math.nan, 0, 0))[0], x)]

        def put(v: VehicleState) -> None:
            for n in wrong(v):
                ptype = self.values.get((v.index, n), (0, M.MAV_PARAM_TYPE_REAL32, 0))[1]
                x = float(wanted[v][n])
                if ptype == M.MAV_PARAM_TYPE_INT32 and v.dialect.param_bytewise:
                    x = struct.unpack("<f", struct.pack("<i", int(round(x))))[0]
                self._send(
                    v,
                    _encoder("param_set", v.system_id, v.component_id, n.encode(), x, ptype),
                )

        def taken() -> int:
            return sum(len(wanted[v]) - len(wrong(v)) for v in wanted)

        self._until(lambda: [v for v in wanted if wrong(v)], put, timeout_s, answered=taken)
        return {v: wrong(v) for v in wanted if wrong(v)}

    def upload_fence(self, fences: dict[VehicleState, list[Item]], timeout_s: float = 15.0) -> dict[VehicleState, str]:
        """The mission protocol's upload of each vehicle's fence; returns what failed, per vehicle.

        MISSION_COUNT is sent (again) whenever the vehicle has asked for no item for 1 s (a lost
        count, or a lost final MISSION_ACK) or cancelled the upload (its own timeouts); every
        MISSION_REQUEST(_INT) is answered at once by the I/O thread. Any other refusal is final."""
        since = time.monotonic()
        again = (M.MAV_MISSION_OPERATION_CANCELLED, M.MAV_MISSION_INVALID_SEQUENCE, M.MAV_MISSION_ERROR)
        for v, items in fences.items():
            self.uploads[v.index] = list(items)
            self.acks.pop(v.index, None)
            self.requested.pop(v.index, None)

        def ack(v: VehicleState) -> int | None:
            result, t = self.acks.get(v.index, (0, -math.inf))
            return result if t >= since else None

        def count(v: VehicleState) -> None:
            if self.requested.get(v.index, -math.inf) < time.monotonic() - 1.0 or ack(v) is not None:
                self.acks.pop(v.index, None)
                n = len(fences[v])
                self._send(v, _encoder("mission_count", v.system_id, v.component_id, n, FENCE))

        left = self._until(lambda: [v for v in fences if ack(v) is None or ack(v) in again], count, timeout_s, 1.0)
        failed = {v: "no MISSION_ACK" for v in left}
        names = M.enums["MAV_MISSION_RESULT"]
        for v in fences:
            self.uploads.pop(v.index, None)
            result = ack(v)
            if v not in failed and result != M.MAV_MISSION_ACCEPTED:
                failed[v] = f"refused: {names[result].name if result in names else result}"
        return failed

    def download_fence(
        self, vehicles: Sequence[VehicleState], timeout_s: float = 8.0
    ) -> dict[VehicleState, list[Item]]:
        """The mission protocol's download of each vehicle's fence (vehicles that do not answer are
        left out): MISSION_REQUEST_LIST, then each item in order, the next asked for as the last
        one arrives (I/O thread, ``_request_next``) and the same one again after 0.5 s without
        it; a transfer the vehicle ended with an error starts again from its count."""
        for v in vehicles:
            self.counts.pop(v.index, None)
            self.items.pop(v.index, None)
            self.restart.discard(v.index)
            self.downloading.add(v.index)

        def done(v: VehicleState) -> bool:
            return v.index in self.counts and self._next_missing(v) is None and v.index not in self.restart

        def ask(v: VehicleState) -> None:
            if v.index in self.restart or v.index not in self.counts:
                self.restart.discard(v.index)
                self.counts.pop(v.index, None)
                self.items.pop(v.index, None)
                self._send(v, _encoder("mission_request_list", v.system_id, v.component_id, FENCE))
            else:
                self._request_next(v)

        try:
            self._until(lambda: [v for v in vehicles if not done(v)], ask, timeout_s)
        finally:
            self.downloading.difference_update(v.index for v in vehicles)
        out = {}
        for v in vehicles:
            if done(v):
                got = self.items.get(v.index, {})
                out[v] = [got[k] for k in range(self.counts[v.index])]
                self._send(
                    v,
                    _encoder("mission_ack", v.system_id, v.component_id, M.MAV_MISSION_ACCEPTED, FENCE),
                )
        return out

    # --- preflight and after landing --------------------------------------------------------------
    def apply(self) -> list[Check]:
        """Set (unless ``--keep-vehicle-params`` or ``--dry-run``) and read back the failsafe and
        fence parameters, upload and download the fence (unless ``--no-fence`` or ``--dry-run``);
        the checks say what each vehicle will do, and fail where it is not what was asked for."""
        fleet, opt = self.fleet, self.fleet.opt
        vehicles = list(fleet.vehicles)
        action, checks = choose_failsafe_action(fleet.plan, fleet.radius_m, opt.failsafe_action)
        if type(fleet.transport).send_message is Transport.send_message:
            text = "this backend cannot set a fence or failsafe parameters (use the pymavlink backend)"
            checks.append(Check(None, "backstops", True, f"WARNING: {text}: the vehicles keep their own"))
            return checks
        lo, hi = fence_corners_enu(fleet.plan, opt.fence_margin_m)
        wanted: dict[VehicleState, dict[str, float]] = {}
        fences: dict[VehicleState, list[Item]] = {}
        for v in vehicles:
            home_z = float(v.position_enu[2]) if v.position_enu is not None else 0.0
            wanted[v] = v.dialect.backstop_params(
                action, opt.gcs_timeout_s, float(hi[2] - home_z) if opt.fence else None
            )
            origin = fleet.origin if fleet.origin is not None else v.ekf_origin
            if opt.fence and origin is not None:
                fences[v] = fence_items(lo, hi, origin)
            elif opt.fence:
                checks.append(
                    Check(
                        v.id,
                        "fence",
                        False,
                        "no EKF origin (GPS_GLOBAL_ORIGIN) to place the fence by; fly with --no-fence",
                    )
                )
        touched = tuple(fleet.transport.touches_params)  # what the backend itself changes in flight
        names = {v: sorted(set(wanted[v]) | set(v.dialect.report_params) | set(touched)) for v in vehicles}
        own = self.read(names)
        for v in vehicles:
            unknown = [n for n in wanted[v] if n not in own[v]]
            if unknown:
                checks.append(Check(v.id, "parameters", False, f"no PARAM_VALUE for {', '.join(unknown)}"))
        if any(not c.ok for c in checks):
            return checks
        change = not (opt.keep_vehicle_params or opt.dry_run)
        if not opt.dry_run:  # put back after landing: what we set, and what the backend changes
            self.saved = {
                v: {n: own[v][n] for n in [*(wanted[v] if change else ()), *touched] if n in own[v]} for v in vehicles
            }
        if change:
            failed = self.write(wanted)
            checks += [Check(v.id, "parameters", False, f"not taken: {', '.join(n)}") for v, n in failed.items()]
        if fences and not opt.dry_run:
            self.own_fence = self.download_fence(list(fences))
            bad = self.upload_fence(fences)
            back = self.download_fence([v for v in fences if v not in bad])
            for v in fences:
                why = bad.get(v) or ("" if back.get(v) == fences[v] else "read back differs")
                checks.append(
                    Check(v.id, "fence upload", not why, why or f"{len(fences[v])}-vertex inclusion polygon read back")
                )
        now = self.read(names)
        for v in vehicles:
            p = dict(own[v]) | dict(now[v])
            acts, fence_text = v.dialect.fence_text(p)
            gcs_text = v.dialect.gcs_loss_text(p)
            if opt.fence and opt.dry_run:
                sets = ", ".join(f"{n}={x:g}" for n, x in wanted[v].items())
                box = f"{lo[0]:.1f}..{hi[0]:.1f} m east, {lo[1]:.1f}..{hi[1]:.1f} m north, ceiling {hi[2]:.1f} m"
                checks.append(Check(v.id, "fence", True, f"would upload a fence ({box}) and set {sets}"))
            elif opt.fence:
                why = (
                    ""
                    if acts
                    else ": the vehicle will not act on it (drop --keep-vehicle-params or fly with --no-fence)"
                )
                checks.append(Check(v.id, "fence", acts, fence_text + why))
            else:
                checks.append(
                    Check(v.id, "fence", True, f"none uploaded (--no-fence); the vehicle's own: {fence_text}")
                )
            checks.append(
                Check(v.id, "on GCS loss", True, gcs_text if "nothing" not in gcs_text else "WARNING: " + gcs_text)
            )
            if change:
                off = [n for n, x in wanted[v].items() if not _same(p.get(n, math.nan), x)]
                if off:
                    checks.append(Check(v.id, "parameters", False, f"read back differs: {', '.join(off)}"))
            self.summary[v.id] = {
                "autopilot": v.dialect.name,
                "action": action,
                "on_gcs_loss": gcs_text,
                "on_fence_breach": fence_text if opt.fence else "no fence (--no-fence)",
                "failsafe_delay_s": delay if math.isfinite(delay := v.dialect.failsafe_delay_s(p)) else None,
                "params": {n: p[n] for n in sorted(p)},
                "set": change,
            }
        for v in vehicles:
            s = self.summary[v.id]
            text = f"{v.id}: backstops: on GCS loss: {s['on_gcs_loss']}; on fence breach: {s['on_fence_breach']}"
            fleet.event("info", v, text, backstops=s)
            fleet.say(f"{v.id} if the ground station disappears: {s['on_gcs_loss']}; fence: {s['on_fence_breach']}")
        return checks

    def restore(self) -> None:
        """After a normal landing: the vehicles' own parameter values (none were changed with
        ``--keep-vehicle-params``) and their own fence again; what did not take is said and recorded."""
        fleet = self.fleet
        saved = {v: p for v, p in self.saved.items() if p and not v.lost}
        fences = {v: items for v, items in self.own_fence.items() if not v.lost}
        failed = self.write(saved) if saved else {}
        failed_fence = self.upload_fence(fences) if fences else {}
        for v in fleet.vehicles:
            if v not in saved and v not in fences:
                continue
            why = ", ".join(failed.get(v, [])) + (f" fence {failed_fence[v]}" if v in failed_fence else "")
            text = f"{v.id}: its own parameters and fence restored" if not why else f"{v.id}: not restored: {why}"
            fleet.event("info" if not why else "error", v, text, restored=saved.get(v, {}))
            if why:
                fleet.say(text)
        self.saved, self.own_fence = {}, {}


def set_backstops(fleet: Fleet) -> Backstops:
    """The preflight phase's second half: ``Backstops.apply`` for the fleet, its checks added to
    ``fleet.checks`` (the report, ``--dry-run``'s list). A failing one is recorded as an error,
    the vehicles' own values are put back, and ``FlightAborted`` names it; warnings are said."""
    backstops = Backstops(fleet)
    checks = backstops.apply()
    fleet.checks += checks
    for c in checks:
        if c.ok and c.detail.startswith("WARNING"):
            fleet.event("info", None, f"preflight: {c}", warning=True)
            fleet.say(f"{c.vehicle_id + ': ' if c.vehicle_id else ''}{c.name}: {c.detail}")
    failed = [c for c in checks if not c.ok]
    for c in failed:
        fleet.event("error", None, f"preflight: {c}")
    if failed:
        backstops.restore()
        raise FlightAborted("preflight failed: " + "; ".join(str(c)[5:] for c in failed))
    return backstops
