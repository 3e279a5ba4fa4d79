"""What a recorded flight did, measured against the plan it flew.

``analyse_flight(flight)`` compares every recorded vehicle position with the plan sampled exactly
(``Trajectory.sample``) at the same plan time: plan time 0 is the synchronised start the flight
recorded (the ``start`` event's ``t0_ns``). Per vehicle: RMS and max tracking error over the plan
``[0, T]`` (up to the abort, if the flight was aborted; every LOCAL_POSITION_NED received, from the
raw frames, see ``flown_tracks``), the final goal error (the last position at or before ``T +
settle_s``, the moment the ground station measured it too), the closest approach flown to any other
vehicle and to whom (in the mission's metric ``||(dx, dy, dz / s)||``, on tracks interpolated to a
common time grid), next to what the plan itself implies; every pair that flew closer than R
(``below_r``: said as ``BELOW R`` in the text), and the closest pair over time, flown and planned
(the plot's separation panel); the aborts and their reasons; how much of a truncated file was
recovered.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from groundstation.recording import Flight, read_flight
from groundstation.replay.formations import FormationReplay, format_formations, formation_errors

#: Interpolation grid for the flown closest approach (Hz).
SEPARATION_GRID_HZ = 50.0


@dataclass
class VehicleReplay:
    id: str
    samples: int  # recorded positions within the plan window
    rms_tracking_error_m: float | None
    max_tracking_error_m: float | None
    goal_error_m: float | None
    closest_approach_m: float | None
    closest_to: str | None
    planned_closest_approach_m: float | None
    planned_closest_to: str | None
    rx_frames: int
    tx_frames: int


@dataclass
class Abort:
    t_s: float | None  # plan time (None: before the start)
    vehicle_id: str | None
    reason: str


@dataclass
class ReplayReport:
    path: str
    mission: str
    radius_m: float | None
    duration_s: float | None
    started: bool
    recovered: bool
    bytes_read: int
    bytes_total: int
    damage: str | None
    message_count: int
    vehicles: list[VehicleReplay]
    aborts: list[Abort]
    events: int
    closest_approach_m: float | None = None
    closest_pair: tuple[str, str] | None = None
    planned_closest_approach_m: float | None = None
    notes: list[str] = field(default_factory=list)
    formations: list[FormationReplay] = field(default_factory=list)
    #: every pair that flew closer than R, closest first (empty: separation kept)
    below_r: list[BelowR] = field(default_factory=list)
    #: the closest pair over plan time: flown (``SEPARATION_GRID_HZ``) and planned (not in the JSON)
    separation_t_s: np.ndarray | None = None
    flown_separation_m: np.ndarray | None = None
    planned_separation_t_s: np.ndarray | None = None
    planned_separation_m: np.ndarray | None = None

    def to_json(self) -> dict:
        def num(x):
            return None if x is None or not math.isfinite(x) else round(float(x), 4)

        return {
            "path": self.path,
            "mission": self.mission,
            "radius_m": self.radius_m,
            "duration_s": self.duration_s,
            "started": self.started,
            "recovered": self.recovered,
            "bytes_read": self.bytes_read,
            "bytes_total": self.bytes_total,
            "damage": self.damage,
            "message_count": self.message_count,
            "events": self.events,
            "closest_approach_m": num(self.closest_approach_m),
            "closest_pair": list(self.closest_pair) if self.closest_pair else None,
            "planned_closest_approach_m": num(self.planned_closest_approach_m),
            "closest_approach_below_r": bool(self.below_r),
            "below_r": [
                {"pair": list(b.pair), "closest_m": num(b.closest_m), "t_s": num(b.t_s), "planned_m": num(b.planned_m)}
                for b in self.below_r
            ],
            "aborts": [{"t_s": num(a.t_s), "vehicle_id": a.vehicle_id, "reason": a.reason} for a in self.aborts],
            "vehicles": [
                {
                    "id": v.id,
                    "samples": v.samples,
                    "rms_tracking_error_m": num(v.rms_tracking_error_m),
                    "max_tracking_error_m": num(v.max_tracking_error_m),
                    "goal_error_m": num(v.goal_error_m),
                    "closest_approach_m": num(v.closest_approach_m),
                    "closest_to": v.closest_to,
                    "planned_closest_approach_m": num(v.planned_closest_approach_m),
                    "planned_closest_to": v.planned_closest_to,
                    "rx_frames": v.rx_frames,
                    "tx_frames": v.tx_frames,
                }
                for v in self.vehicles
            ],
            "notes": self.notes,
            "formations": [
                {
                    "name": f.name,
                    "arrive_s": f.arrive_s,
                    "leave_s": f.leave_s,
                    "rms_error_m": num(f.rms_error_m()),
                    "max_error_m": num(f.worst.max_error_m) if f.worst else None,
                    "worst": f.worst.id if f.worst else None,
                    "vehicles": [
                        {
                            "id": v.id,
                            "point_m": v.point_m,
                            "samples": v.samples,
                            "rms_error_m": num(v.rms_error_m),
                            "max_error_m": num(v.max_error_m),
                        }
                        for v in f.vehicles
                    ],
                }
                for f in self.formations
            ],
        }

    def format(self) -> str:
        def f(x):
            return "-" if x is None or not math.isfinite(x) else f"{x:.3f}"

        lines = [f"flight {self.path}: mission {self.mission}, {self.message_count} messages"]
        if self.recovered:
            lines.append(
                f"  recovered a truncated recording: {self.bytes_read} of {self.bytes_total} bytes "
                f"intact ({100.0 * self.bytes_read / max(self.bytes_total, 1):.1f} %)"
                + (f"; {self.damage}" if self.damage else "")
            )
        if not self.started:
            lines.append("  the plan was never started (no synchronised start recorded)")
        lines.append(
            f"  {'vehicle':<10} {'rms track m':>11} {'max track m':>11} {'goal err m':>10} "
            f"{'closest m':>9} {'to':<8} {'planned m':>9} {'rx':>7} {'tx':>7}"
        )
        for v in self.vehicles:
            lines.append(
                f"  {v.id:<10} {f(v.rms_tracking_error_m):>11} {f(v.max_tracking_error_m):>11} "
                f"{f(v.goal_error_m):>10} {f(v.closest_approach_m):>9} {v.closest_to or '-':<8} "
                f"{f(v.planned_closest_approach_m):>9} {v.rx_frames:>7} {v.tx_frames:>7}"
            )
        if self.closest_pair:
            lines.append(
                f"  closest approach flown {f(self.closest_approach_m)} m "
                f"({self.closest_pair[0]}-{self.closest_pair[1]}), planned "
                f"{f(self.planned_closest_approach_m)} m, R = {self.radius_m} m"
                + (" (BELOW R)" if self.below_r else "")
            )
        for b in self.below_r:
            lines.append(
                f"  BELOW R: {b.pair[0]}-{b.pair[1]} flew {b.closest_m:.3f} m apart at plan time {b.t_s:.2f} s "
                f"(R = {self.radius_m} m; planned {f(b.planned_m)} m)"
            )
        if self.formations:
            lines += format_formations(self.formations, f)
        for a in self.aborts:
            when = "before the start" if a.t_s is None else f"at plan time {a.t_s:.2f} s"
            lines.append(f"  ABORT {when}: {a.reason}")
        for n in self.notes:
            lines.append(f"  note: {n}")
        return "\n".join(lines)


def _metric(d: np.ndarray, vscale: float) -> np.ndarray:
    d = np.array(d, dtype=float)
    d[..., 2] /= vscale
    return np.sqrt(np.sum(d * d, axis=-1))


def _closest(tracks: np.ndarray, ids: list[str], vscale: float, radius_m: float | None = None):
    """Per vehicle closest approach over time: tracks (N, n, 3) with NaN where unknown.

    Also the closest pair at each of the n samples (NaN where fewer than two are known) and
    every pair that came closer than ``radius_m``: ``(a, b, closest_m, sample index)``."""
    n_veh = tracks.shape[0]
    best = np.full(n_veh, np.inf)
    to: list[str | None] = [None] * n_veh
    over_time = np.full(tracks.shape[1], np.nan)
    below: list[tuple[str, str, float, int]] = []
    for i in range(n_veh):
        for j in range(i + 1, n_veh):
            d_t = _metric(tracks[i] - tracks[j], vscale)
            over_time = np.fmin(over_time, d_t)
            d = d_t[np.isfinite(d_t)]
            if d.size == 0:
                continue
            m = float(d.min())
            if radius_m is not None and m < radius_m:
                below.append((ids[i], ids[j], m, int(np.nanargmin(d_t))))
            if m < best[i]:
                best[i], to[i] = m, ids[j]
            if m < best[j]:
                best[j], to[j] = m, ids[i]
    below.sort(key=lambda b: b[2])
    return best, to, over_time, below


@dataclass
class BelowR:
    """Two vehicles that flew closer than R (mission metric): how close, and when (plan time)."""

    pair: tuple[str, str]
    closest_m: float
    t_s: float
    planned_m: float | None  # what the plan itself implies for this pair


@dataclass
class Track:
    """Positions of one vehicle in the mission's ENU frame, ``t_ns`` receive times."""

    t_ns: np.ndarray
    position_m: np.ndarray
    source: str  # "mavlink" (every LOCAL_POSITION_NED received) or "decoded" (/vehicles/<id>/state)


def flown_tracks(flight: Flight) -> dict[str, Track]:
    """Every vehicle's flown positions, at full telemetry rate when the raw frames are recorded.

    From ``/mavlink/<id>/rx``: every LOCAL_POSITION_NED, converted to the mission frame with
    the vehicle's EKF origin as recorded (the ``EKF origin`` events) exactly as the flight did
    (``setpoints.FrameTransform``); positions before the origin was known are skipped when the
    mission has an ``origin``. Vehicles without raw frames (``--backend mavsdk``) use the decoded
    positions the recorder wrote (``/vehicles/<id>/state``, decimated).
    """
    from groundstation.mavlink.setpoints import FrameTransform
    from groundstation.mavlink.telemetry import GeoPoint
    from groundstation.wire import mavlink2

    plan = flight.plan
    mission_origin = getattr(plan.mission, "origin", None) if plan is not None else None
    ids = plan.ids if plan is not None else list(flight.vehicles)
    out: dict[str, Track] = {}
    for vid in ids:
        rx = flight.mavlink.get(vid, {}).get("rx", [])
        origins = sorted(
            (e.t_ns, GeoPoint(e.data["lat_deg"], e.data["lon_deg"], e.data["alt_m"]))
            for e in flight.events
            if e.vehicle_id == vid and "lat_deg" in e.data and "EKF origin" in e.message
        )
        t_list, p_list = [], []
        if rx:
            parser = mavlink2.MAVLink(None)
            parser.robust_parsing = True
            k, tf = 0, (FrameTransform.swap() if mission_origin is None else None)
            for t_ns, frame in rx:
                if frame[:1] != b"\xfd" or len(frame) < 10 or frame[7:10] != b"\x20\x00\x00":
                    continue  # only LOCAL_POSITION_NED (id 32) is decoded
                if mission_origin is not None:
                    while k < len(origins) and origins[k][0] <= t_ns:
                        tf = FrameTransform.between(mission_origin, origins[k][1])
                        k += 1
                if tf is None:
                    continue  # no EKF origin recorded yet: the frame cannot be placed
                try:
                    msgs = parser.parse_buffer(frame) or []
                except mavlink2.MAVError:
                    continue
                for m in msgs:
                    if m.get_msgId() == mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
                        t_list.append(t_ns)
                        p_list.append(tf.to_enu(np.array([m.x, m.y, m.z])))
        if t_list:
            out[vid] = Track(np.array(t_list, dtype=np.int64), np.array(p_list), "mavlink")
        elif vid in flight.vehicles and flight.vehicles[vid].t_ns.size:
            d = flight.vehicles[vid]
            out[vid] = Track(d.t_ns, d.position_m, "decoded")
    return out


def analyse_flight(flight: Flight) -> ReplayReport:
    """The numbers ``gs replay`` prints (see the module docstring)."""
    plan = flight.plan
    notes: list[str] = []
    start = next((e for e in flight.events if e.kind == "start" and "t0_ns" in e.data), None)
    t0_ns = int(start.data["t0_ns"]) if start is not None else None
    settle_s = float(start.data.get("settle_s", 1.0)) if start is not None else 1.0
    aborts = [
        Abort(None if t0_ns is None or e.t_ns < t0_ns else (e.t_ns - t0_ns) / 1e9, e.vehicle_id, e.message)
        for e in flight.events
        if e.kind == "abort"
    ]
    # one abort per reason: the flight thread repeats the I/O thread's record of it
    seen, unique = set(), []
    for a in aborts:
        if a.reason not in seen:
            seen.add(a.reason)
            unique.append(a)
    aborts = unique
    # the plan is followed until its end, or until an abort made everyone brake
    t_stop = min((a.t_s for a in aborts if a.t_s is not None), default=math.inf)
    ids = plan.ids if plan is not None else list(flight.vehicles)
    if plan is None:
        notes.append("the recording holds no plan: tracking errors cannot be computed")
    vscale = float(plan.mission.vertical_scale) if plan is not None else 1.0
    T = plan.duration_s if plan is not None else 0.0  # read only where there is a plan
    vehicles: list[VehicleReplay] = []
    grid = None
    if plan is not None and t0_ns is not None:
        grid = np.arange(0.0, T + 1e-9, 1.0 / SEPARATION_GRID_HZ)
    tracks = flown_tracks(flight)
    cut_short = False  # the recording stops mid-plan with no abort: the ground station died
    if plan is not None and t0_ns is not None and not aborts:
        ends = [int(t.t_ns.max()) for t in tracks.values() if t.t_ns.size]
        end_s = (max(ends) - t0_ns) / 1e9 if ends else None
        if end_s is not None and 0.0 <= end_s < T:
            cut_short = True
            notes.append(
                f"the recording ends at plan time {end_s:.1f} s of {T:.1f} s with no abort recorded: "
                "the ground station stopped mid-plan (killed, or its machine failed); what the vehicles "
                "did next is theirs (their failsafes)"
            )
    flown = []
    for i, vid in enumerate(ids):
        track = tracks.get(vid)
        frames = flight.mavlink.get(vid, {})
        rx, tx = len(frames.get("rx", [])), len(frames.get("tx", []))
        rms = mx = goal = None
        n = 0
        on_grid = np.full((0 if grid is None else grid.size, 3), np.nan)
        if plan is not None and t0_ns is not None and track is not None and track.t_ns.size:
            tp = (track.t_ns - t0_ns) / 1e9
            tr = plan.trajectories[i]
            inside = (tp >= 0.0) & (tp <= min(T, t_stop))
            n = int(inside.sum())
            if n:
                sp = tr.sample(tp[inside])[0]
                err = np.linalg.norm(track.position_m[inside] - sp, axis=1)
                rms, mx = float(np.sqrt(np.mean(err * err))), float(err.max())
            before = np.flatnonzero(tp <= T + settle_s)
            last = int(before[np.argmax(tp[before])]) if before.size else -1  # the latest, in any file order
            if t_stop < T:
                pass  # aborted before the end: the goal was never the target
            elif before.size and tp[last] >= T:
                goal = float(np.linalg.norm(track.position_m[last] - tr.position_m[-1]))
            elif before.size and n and not cut_short:
                notes.append(f"{vid}: no position after the plan's end: goal error not measured")
            if grid is not None and tp.size >= 2:
                order = np.argsort(tp)
                tps, ps = tp[order], track.position_m[order]
                ok = (grid >= tps[0]) & (grid <= tps[-1])
                for axis in range(3):
                    on_grid[ok, axis] = np.interp(grid[ok], tps, ps[:, axis])
        flown.append(on_grid)
        vehicles.append(VehicleReplay(vid, n, rms, mx, goal, None, None, None, None, rx, tx))
    closest_m = pair = planned_m = None
    radius_m = float(plan.mission.radius_m) if plan is not None else None
    below_r: list[BelowR] = []
    t_fine = planned_sep = flown_sep = None
    if plan is not None and len(ids) >= 2:
        t_fine = np.linspace(0.0, T, plan.trajectories[0].num_steps * 10 + 1)
        planned = np.stack([tr.sample(t_fine)[0] for tr in plan.trajectories])
        pbest, pto, planned_sep, _ = _closest(planned, ids, vscale)
        for v, b, o in zip(vehicles, pbest, pto):
            v.planned_closest_approach_m, v.planned_closest_to = (float(b), o) if math.isfinite(b) else (None, None)
        planned_m = float(np.min(pbest))
        if grid is not None:
            fbest, fto, flown_sep, below = _closest(np.stack(flown), ids, vscale, radius_m)
            for a, b, m, k in below:
                ia, ib = ids.index(a), ids.index(b)
                pm = float(np.min(_metric(planned[ia] - planned[ib], vscale)))
                below_r.append(BelowR((a, b), m, float(grid[k]), pm))
            for v, b, o in zip(vehicles, fbest, fto):
                v.closest_approach_m, v.closest_to = (float(b), o) if math.isfinite(b) else (None, None)
            if np.isfinite(fbest).any():
                k = int(np.nanargmin(np.where(np.isfinite(fbest), fbest, np.nan)))
                closest_m, pair = float(fbest[k]), (ids[k], fto[k])
    formations = []
    if plan is not None and plan.formations is not None and t0_ns is not None:
        formations = formation_errors(plan, tracks, t0_ns, t_stop)
    return ReplayReport(
        path=flight.path,
        mission=getattr(plan.mission, "name", "") if plan else "",
        radius_m=float(plan.mission.radius_m) if plan else None,
        duration_s=T,
        started=t0_ns is not None,
        recovered=flight.recovered,
        bytes_read=flight.bytes_read,
        bytes_total=flight.bytes_total,
        damage=flight.damage,
        message_count=flight.message_count,
        vehicles=vehicles,
        aborts=aborts,
        events=len(flight.events),
        closest_approach_m=closest_m,
        closest_pair=pair,
        planned_closest_approach_m=planned_m,
        notes=notes,
        formations=formations,
        below_r=below_r,
        separation_t_s=grid if flown_sep is not None else None,
        flown_separation_m=flown_sep,
        planned_separation_t_s=t_fine,
        planned_separation_m=planned_sep,
    )


def replay_file(path) -> tuple[Flight, ReplayReport]:
    flight = read_flight(path)
    return flight, analyse_flight(flight)
