"""Plan files: ``write_plan_mcap`` and ``read_plan_mcap`` (docs/recording.md, "Plan file").

At log time 0: ``/mission`` (the mission; for a show, the show as one mission), ``/show`` (a
show's), ``/plan`` (the ``groundstation.plan.v1`` document plus ``assignment``), ``/plan/stats``,
``/plan/paths`` (every path, the obstacles and a show's formations as a ``foxglove.SceneUpdate``);
then a timeline with log time = plan time, so scrubbing Foxglove's timeline flies the plan:
``/plan/poses``, ``/plan/vehicles`` (one ellipsoid per vehicle the size of its avoidance volume)
and, for a show, ``/plan/formations`` and ``/plan/log`` at every arrival and departure.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Protocol

import numpy as np

from groundstation.errors import InputError, MissionError
from groundstation.mission import Sphere, mission_from_dict, mission_to_dict
from groundstation.recording.foxglove import FRAME_ID, entity, label, pose, rgba, sphere, stamp, vec3
from groundstation.recording.mcap_io import JsonTemplate, McapOut, McapScan, dumps, loads
from groundstation.show import show_from_dict, show_to_dict
from groundstation.trajectory import PLAN_FORMAT, FormationSpan, Plan, trajectories_from_json


class TopicWriter(Protocol):
    """Where ``write_plan_topics`` writes: an ``McapOut``, or the live view (``live.py``)."""

    def json(self, topic: str, schema_name: str, message: dict, t_ns: int) -> None: ...

    def raw_json(self, topic: str, schema_name: str, text: str, t_ns: int) -> None: ...


def _obstacle_entity(plan: Plan, t_ns: int) -> dict:
    """Obstacles as grey translucent spheres and vertical cylinders (unbounded ones clipped to
    the workspace box, or to the paths' height range plus a metre)."""
    mission = plan.mission
    z = plan.positions_m()[:, :, 2]
    z_lo = mission.limits.position_min_m[2] if np.isfinite(mission.limits.position_min_m[2]) else z.min() - 1
    z_hi = mission.limits.position_max_m[2] if np.isfinite(mission.limits.position_max_m[2]) else z.max() + 1
    grey = {"r": 0.6, "g": 0.6, "b": 0.65, "a": 0.45}
    spheres, cylinders = [], []
    for ob in mission.obstacles:
        if isinstance(ob, Sphere):
            spheres.append(sphere(ob.center_m, 2 * ob.radius_m, grey))
        else:
            lo, hi = max(ob.z_min_m, z_lo), min(ob.z_max_m, z_hi)
            centre = [ob.center_m[0], ob.center_m[1], (lo + hi) / 2]
            d = 2 * float(ob.radius_m)
            cylinders.append(
                {
                    "pose": pose(centre),
                    "size": {"x": d, "y": d, "z": float(hi - lo)},
                    "bottom_scale": 1.0,
                    "top_scale": 1.0,
                    "color": grey,
                }
            )
    return entity("obstacles", t_ns, spheres=spheres, cylinders=cylinders)


def _paths_scene(plan: Plan, t_ns: int, subsamples: int = 4) -> str:
    """One entity per vehicle (path line strip, start and goal spheres, a label) plus obstacles
    and a show's formations, as JSON text (the line strips' points through ``JsonTemplate``)."""
    t = np.linspace(0.0, plan.duration_s, plan.trajectories[0].num_steps * subsamples + 1)
    texts = []
    point = JsonTemplate(vec3([JsonTemplate.NUM] * 3))
    for i, tr in enumerate(plan.trajectories):
        p = tr.sample(t)[0]
        line = {
            "type": 0,
            "pose": pose([0, 0, 0]),
            "thickness": 0.03,
            "scale_invariant": False,
            "points": [JsonTemplate.LIST],
            "color": rgba(i),
            "colors": [],
            "indices": [],
        }
        ends = [sphere(tr.position_m[0], 0.15, rgba(i)), sphere(tr.position_m[-1], 0.25, rgba(i, 0.5))]
        path = JsonTemplate(
            entity(
                f"path/{tr.vehicle_id}",
                t_ns,
                lines=[line],
                spheres=ends,
                texts=[label(tr.position_m[0], tr.vehicle_id)],
            )
        )
        points = ",".join([point.text] * len(p)) % tuple(p.ravel().tolist())  # one format call per path
        texts.append(path % points)
    entities = []
    if plan.mission.obstacles:
        entities.append(_obstacle_entity(plan, t_ns))
    for f, formation in enumerate(getattr(plan.show, "formations", None) or ()):
        grey = {"r": 0.85, "g": 0.85, "b": 0.85, "a": 0.5}
        centre = formation.points_m.mean(axis=0)
        entities.append(
            entity(
                f"formation/{formation.name}",
                t_ns,
                spheres=[sphere(p, 0.12, grey) for p in formation.points_m],
                texts=[label(centre + [0, 0, np.ptp(formation.points_m[:, 2]) / 2], f"{f + 1}. {formation.name}", 0.5)],
            )
        )
    texts += [dumps(e).decode() for e in entities]
    return JsonTemplate({"deletions": [], "entities": [JsonTemplate.LIST]}) % ",".join(texts)


def write_plan_topics(out: TopicWriter, plan: Plan, t_ns: int) -> None:
    """``/mission``, ``/show`` (a show's plan), ``/plan``, ``/plan/stats`` and ``/plan/paths``,
    all at log time ``t_ns``, in this order (``read_plan_mcap`` stops after ``/plan/stats``)."""
    doc = plan.to_json()
    doc["assignment"] = None if plan.assignment is None else [int(i) for i in plan.assignment]
    out.json("/mission", "groundstation.mission.v1", mission_to_dict(plan.mission), t_ns)
    if plan.show is not None:
        out.json("/show", "groundstation.show.v1", show_to_dict(plan.show), t_ns)
    out.json("/plan", PLAN_FORMAT, doc, t_ns)
    out.json("/plan/stats", "groundstation.plan_stats", plan.stats or {}, t_ns)
    out.raw_json("/plan/paths", "foxglove.SceneUpdate", _paths_scene(plan, t_ns), t_ns)


def _write_plan_timeline(out: McapOut, plan: Plan, rate_hz: float) -> None:
    """``/plan/poses`` and ``/plan/vehicles`` every ``1 / rate_hz`` s, log time = plan time."""
    T = plan.duration_s
    n = int(math.floor(T * rate_hz + 1e-9))
    t = np.arange(n + 1) / rate_hz
    if T - t[-1] > 1e-9:
        t = np.append(t, T)
    p = np.stack([tr.sample(t)[0] for tr in plan.trajectories])  # (N, n, 3)
    R, s = float(plan.mission.radius_m), float(plan.mission.vertical_scale)
    X, TIME, LIST = [JsonTemplate.NUM] * 3, JsonTemplate.TIME, JsonTemplate.LIST
    poses = JsonTemplate({"timestamp": stamp(TIME), "frame_id": FRAME_ID, "poses": [LIST]})
    one_pose = JsonTemplate(pose(X))
    scene = JsonTemplate({"deletions": [], "entities": [LIST]})
    dz = 0.5 * R * s + 0.15  # labels above the avoidance ellipsoids
    entities = [
        JsonTemplate(
            entity(
                f"vehicle/{tr.vehicle_id}",
                TIME,
                spheres=[sphere(X, R, rgba(i, 0.6), s)],
                texts=[label(X, tr.vehicle_id, 0.0)],
            )
        )
        for i, tr in enumerate(plan.trajectories)
    ]
    # each frame's whole text is one template, filled by one format call (not one per vehicle):
    # the same bytes, a third of the time at 100 vehicles
    poses_frame = poses.text.replace("%s", ",".join([one_pose.text] * len(entities)))
    scene_frame = scene.text.replace("%s", ",".join(e.text for e in entities))
    slots = np.empty((len(entities), 8))  # per vehicle: sec, nsec, x, y, z (sphere), x, y, z + dz (label)
    for k, tk in enumerate(t):
        t_ns = int(round(tk * 1e9))
        sec, nsec = divmod(t_ns, 1_000_000_000)
        here = p[:, k]
        out.raw_json("/plan/poses", "foxglove.PosesInFrame", poses_frame % (sec, nsec, *here.ravel().tolist()), t_ns)
        slots[:, 0], slots[:, 1], slots[:, 2:5], slots[:, 5:8] = sec, nsec, here, here
        slots[:, 7] += dz
        out.raw_json("/plan/vehicles", "foxglove.SceneUpdate", scene_frame % tuple(slots.ravel().tolist()), t_ns)
    _write_formation_events(out, plan)


def _write_formation_events(out: McapOut, plan: Plan) -> None:
    """A show's ``/plan/formations`` and ``/plan/log`` (foxglove.Log) at each formation's
    arrival and departure, log time = plan time: the formations on Foxglove's timeline."""
    formations = plan.formations or []
    for f, span in enumerate(formations):
        for event, t_s in (("arrive", span.arrive_s), ("leave", span.leave_s)):
            t_ns = int(round(t_s * 1e9))
            out.json(
                "/plan/formations", "groundstation.formation", {"event": event, "index": f, **span.to_json()}, t_ns
            )
            verb = "arrive at" if event == "arrive" else "leave"
            out.json(
                "/plan/log",
                "foxglove.Log",
                {
                    "timestamp": stamp(t_ns),
                    "level": 2,
                    "name": "plan",
                    "file": "",
                    "line": 0,
                    "message": f"{verb} formation {f + 1} of {len(formations)}: {span.name}",
                },
                t_ns,
            )


def write_plan_mcap(path, plan: Plan, rate_hz: float = 10.0) -> None:
    """Write ``plan`` as an MCAP plan file (module docstring; docs/recording.md).

    The file is written next to ``path`` and renamed into place, so a reader never sees half a
    plan. Raises ``InputError`` when the file cannot be written.
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".part")
    try:
        with open(tmp, "wb") as f:
            out = McapOut(f, chunk_size=1024 * 1024)
            write_plan_topics(out, plan, 0)
            _write_plan_timeline(out, plan, rate_hz)
            out.writer.finish()
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise InputError(f"{path}: cannot write the plan file: {e.strerror or e}") from None


def plan_from_messages(path, mission_doc, plan_doc, stats, show_doc=None) -> Plan:
    """Rebuild a ``Plan`` from the ``/mission``, ``/plan``, ``/plan/stats`` (and a show's
    ``/show``) messages."""
    try:
        mission = mission_from_dict(mission_doc)
    except MissionError as e:
        raise InputError(f"{path}: /mission: {e}") from None
    if not isinstance(plan_doc, dict) or plan_doc.get("format") != PLAN_FORMAT:
        got = plan_doc.get("format") if isinstance(plan_doc, dict) else type(plan_doc).__name__
        raise InputError(f"{path}: /plan: expected format {PLAN_FORMAT!r}, got {got!r}")
    try:
        trajectories = trajectories_from_json(plan_doc)
    except (KeyError, TypeError, ValueError) as e:
        raise InputError(f"{path}: /plan: not a valid {PLAN_FORMAT} document ({type(e).__name__}: {e})") from None
    if not trajectories:
        raise InputError(f"{path}: /plan: the plan has no vehicles")
    assignment = plan_doc.get("assignment")
    show = formations = None
    if show_doc is not None:
        try:
            show = show_from_dict(show_doc)
        except MissionError as e:
            raise InputError(f"{path}: /show: {e}") from None
    if plan_doc.get("formations") is not None:
        try:
            formations = [
                FormationSpan(
                    str(f["name"]), float(f["arrive_s"]), float(f["leave_s"]), tuple(int(i) for i in f["assignment"])
                )
                for f in plan_doc["formations"]
            ]
        except (KeyError, TypeError, ValueError) as e:
            raise InputError(f"{path}: /plan: bad formations ({type(e).__name__}: {e})") from None
    return Plan(
        mission,
        trajectories,
        stats if isinstance(stats, dict) else {},
        None if assignment is None else [int(i) for i in assignment],
        show=show,
        formations=formations,
    )


def read_plan_mcap(path) -> Plan:
    """Read a plan file written by ``write_plan_mcap`` (a flight recording works too).

    Raises ``InputError`` naming the file and what is wrong: missing, not MCAP, no ``/plan``,
    invalid JSON or an invalid mission. Numbers come back exactly as written.
    """
    wanted = ("/mission", "/show", "/plan", "/plan/stats")
    found: dict[str, object] = {}
    scan = McapScan(Path(path))
    for topic, _enc, _t, data in scan:
        if topic in wanted and topic not in found:
            found[topic] = loads(path, topic, data)
            if topic == "/plan/stats":  # the last of them (``write_plan_topics``)
                break
    for topic in ("/plan", "/mission"):
        if topic not in found:
            raise InputError(f"{path}: no {topic} message: not a groundstation plan file{scan.where()}")
    return plan_from_messages(path, found["/mission"], found["/plan"], found.get("/plan/stats", {}), found.get("/show"))
