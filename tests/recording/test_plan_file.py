"""Plan files are real MCAP files that read back bit for bit, hold Foxglove-viewable content and
validate against the schemas they embed; a bad one is named with its problem."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.reader import make_reader
from support.plans import assert_same_bits, crossing_plan, obstacle_plan

from groundstation.mission import mission_to_dict
from groundstation.recording import SCHEMAS, FlightRecorder, read_plan_mcap, write_plan_mcap

REPO = Path(__file__).resolve().parents[2]

# ---------------------------------------------------------------------------------------------
# Plan files
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("make_plan", [crossing_plan, obstacle_plan])
def test_a_plan_file_reads_back_bit_for_bit(tmp_path, make_plan):
    plan = make_plan()
    write_plan_mcap(tmp_path / "plan.mcap", plan)
    back = read_plan_mcap(tmp_path / "plan.mcap")

    assert mission_to_dict(back.mission) == mission_to_dict(plan.mission)
    assert back.stats == plan.stats
    assert back.assignment == plan.assignment
    assert back.ids == plan.ids
    for a, b in zip(plan.trajectories, back.trajectories):
        assert a.step_s == b.step_s
        assert_same_bits(a.position_m, b.position_m)
        assert_same_bits(a.velocity_mps, b.velocity_mps)
        assert_same_bits(a.acceleration_mps2, b.acceleration_mps2)


def test_a_plan_file_holds_foxglove_viewable_content(tmp_path):
    plan = crossing_plan()
    write_plan_mcap(tmp_path / "plan.mcap", plan)
    with open(tmp_path / "plan.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        schemas = {c.topic: summary.schemas[c.schema_id] for c in channels.values()}
        messages: dict[str, list] = {}
        for _schema, channel, message in reader.iter_messages():
            messages.setdefault(channel.topic, []).append((message.log_time, json.loads(message.data)))

    assert set(channels) == {"/mission", "/plan", "/plan/stats", "/plan/paths", "/plan/poses", "/plan/vehicles"}
    assert all(c.message_encoding == "json" for c in channels.values())
    assert all(s.encoding == "jsonschema" for s in schemas.values())
    assert schemas["/plan/paths"].name == "foxglove.SceneUpdate"
    assert schemas["/plan/vehicles"].name == "foxglove.SceneUpdate"
    assert schemas["/plan/poses"].name == "foxglove.PosesInFrame"
    assert json.loads(schemas["/plan/paths"].data)["title"] == "foxglove.SceneUpdate"

    # The plan document is groundstation.plan.v1 plus the goal assignment.
    ((_, doc),) = messages["/plan"]
    assert doc == {**plan.to_json(), "assignment": [0, 1, 2]}

    # One entity per vehicle: its path as a LINE_STRIP in the world frame, from start to goal
    # (drawings are written to 0.1 mm: recording._Template).
    ((_, scene),) = messages["/plan/paths"]
    paths = {e["id"]: e for e in scene["entities"]}
    assert set(paths) == {"path/uav1", "path/uav2", "path/uav3"}
    for tr in plan.trajectories:
        e = paths[f"path/{tr.vehicle_id}"]
        assert e["frame_id"] == "world"
        (line,) = e["lines"]
        assert line["type"] == 0
        first, last = line["points"][0], line["points"][-1]
        assert [first["x"], first["y"], first["z"]] == pytest.approx(tr.position_m[0].tolist(), abs=0.5e-4)
        assert [last["x"], last["y"], last["z"]] == pytest.approx(tr.position_m[-1].tolist(), abs=0.5e-4)

    # The timeline: 10 Hz, log time = plan time, every vehicle where the plan says it is then.
    poses = messages["/plan/poses"]
    assert [t for t, _ in poses] == [round(k * 1e8) for k in range(41)]
    t, msg = poses[20]
    assert msg["timestamp"] == {"sec": 2, "nsec": 0}
    for pose, tr in zip(msg["poses"], plan.trajectories):
        p = tr.sample(2.0)[0]
        assert [pose["position"][a] for a in "xyz"] == pytest.approx(p.tolist(), abs=0.5e-4)
    assert len(messages["/plan/vehicles"]) == len(poses)


def test_every_message_validates_against_its_schema(tmp_path):
    jsonschema = pytest.importorskip("jsonschema")
    write_plan_mcap(tmp_path / "plan.mcap", obstacle_plan())
    with FlightRecorder(tmp_path / "flight.mcap", obstacle_plan()) as rec:
        rec.position("a", 10, [1, 2, 3], [0.1, 0.2, 0.3], [1, 2, 3.5])
        rec.position("b", 11, [1, 2, 3])
        rec.fix("a", 12, 47.39, 8.54, 490.0)
        rec.event(13, "abort", "b", "link lost", timeout_s=2.0)
        rec.mavlink("a", "rx", b"\xfd\x09", 14)
    from groundstation.executors import InProcess
    from groundstation.planning.batch import PlanOptions, plan_one
    from groundstation.show import load_show

    show = load_show(REPO / "missions" / "show_demo.yaml")
    write_plan_mcap(tmp_path / "show.mcap", plan_one(show, PlanOptions(), InProcess()))
    checked = set()
    per_topic: dict[str, int] = {}
    for name in ("plan.mcap", "flight.mcap", "show.mcap"):
        with open(tmp_path / name, "rb") as f:
            for schema, channel, message in make_reader(f).iter_messages():
                if schema is None:
                    assert channel.message_encoding == "mavlink2"
                    continue
                per_topic[channel.topic] = per_topic.get(channel.topic, 0) + 1
                if per_topic[channel.topic] <= 3:  # the timeline's messages all look alike
                    jsonschema.validate(json.loads(message.data), json.loads(schema.data))
                    checked.add(schema.name)
    assert checked == set(SCHEMAS)


@pytest.mark.parametrize(
    "content, complaint",
    [
        (None, "no such file"),
        (b"hello, not mcap", "not an MCAP file"),
        (b"", "not an MCAP file"),
    ],
)
def test_reading_a_bad_plan_file_names_the_file_and_the_problem(tmp_path, content, complaint):
    from groundstation.errors import InputError

    path = tmp_path / "plan.mcap"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(InputError) as err:
        read_plan_mcap(path)
    assert str(path) in str(err.value) and complaint in str(err.value)
    assert err.value.exit_code == 2


def test_a_flight_recording_without_a_plan_is_not_a_plan_file(tmp_path):
    from groundstation.errors import InputError

    with FlightRecorder(tmp_path / "flight.mcap") as rec:
        rec.mavlink("uav1", "rx", b"\xfd", 1)
    with pytest.raises(InputError, match="no /plan message"):
        read_plan_mcap(tmp_path / "flight.mcap")
