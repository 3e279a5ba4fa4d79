"""``gs upload --record`` killed with SIGKILL mid-flight (issue 16, item 3): every vehicle reaches a
safe state on its own (land or RTL, ArduCopter holding its last target until then) within its
GCS-loss failsafe timeout plus 5 s,
because preflight set its backstops; and the recording stays readable up to the kill (the
recorder process finishes the file when its input closes).

The simulated vehicles start with their firmware's own defaults where those would not bring
them down: ArduCopter FS_GCS_ENABLE 0 (it stays armed in GUIDED for ever, as the issue saw on
SITL), PX4 COM_OBL_RC_ACT 5 (keeps holding after losing offboard). Only preflight's parameters
land them."""

from __future__ import annotations

import time

import pytest
from support.flying import HOST, free_base, lanes_plan, start_upload, wait_until_mid_plan

from groundstation.recording import read_flight
from groundstation.sim.fleet import SimFleet

#: ``gs upload``'s default --gcs-timeout: the failsafe acts this long after the last GCS message
GCS_TIMEOUT_S = 5.0
SAFE_MODES = {"AUTO.LAND", "AUTO.RTL", "LAND", "RTL"}
OWN_DEFAULTS = {"px4": {"COM_OBL_RC_ACT": 5}, "ardupilot": {"FS_GCS_ENABLE": 0}}


@pytest.mark.parametrize("autopilot, base", [("px4", 150), ("ardupilot", 155)])
def test_kill_9_lands_every_vehicle_on_its_own_and_leaves_a_readable_recording(tmp_path, autopilot, base):
    base = free_base(base, autopilot)
    plan = lanes_plan(duration_s=6.0)
    safe_s: dict[str, float] = {}
    down_s: dict[str, float] = {}
    hold_s: dict[str, float] = {}
    with SimFleet(
        plan.mission,
        autopilot=autopilot,
        instance_base=base,
        host=HOST,
        ekf_delay_s=0.5,
        params=OWN_DEFAULTS[autopilot],
    ) as sim:
        proc = start_upload(tmp_path, plan, base, "--autopilot-ports", autopilot)
        wait_until_mid_plan(sim, plan, proc)
        killed_ns, killed = time.time_ns(), time.monotonic()
        proc.kill()
        _, stderr = proc.communicate(timeout=10)
        modes_at_kill = {s.vehicle_id: s.mode for s in sim.snapshot()}
        while time.monotonic() - killed < GCS_TIMEOUT_S + 5.0 + 30.0 and len(down_s) < len(plan.ids):
            for s in sim.snapshot():
                t = time.monotonic() - killed
                if s.mode == "AUTO.LOITER" and s.vehicle_id not in safe_s:  # PX4's Hold, before its action
                    hold_s.setdefault(s.vehicle_id, t)
                if s.mode in SAFE_MODES:
                    safe_s.setdefault(s.vehicle_id, t)
                if not s.armed:
                    down_s.setdefault(s.vehicle_id, t)
            time.sleep(0.05)
    print(f"{autopilot}: safe mode after {safe_s} s, disarmed on the ground after {down_s} s")
    assert all(m in ("OFFBOARD", "GUIDED") for m in modes_at_kill.values()), modes_at_kill  # killed mid-plan
    assert set(safe_s) == set(plan.ids) and max(safe_s.values()) <= GCS_TIMEOUT_S + 5.0, safe_s
    assert set(down_s) == set(plan.ids), down_s  # landed and disarmed on their own
    if autopilot == "px4":  # Land at once after COM_OF_LOSS_T (1 s), as PX4 SITL did (docs/sitl.md)
        assert all(safe_s[v] < 2.0 for v in plan.ids) and not hold_s, (safe_s, hold_s)
    assert "if the ground station disappears" in stderr
    flight = read_flight(tmp_path / "flight.mcap")
    # the recorder process saw its input close and finished the file (a crash of the recorder
    # itself would leave it without footer: read_flight reads that too, tests/test_recording.py)
    assert flight.plan is not None and flight.bytes_read > 0
    assert any(e.kind == "start" for e in flight.events)
    assert {e.vehicle_id for e in flight.events if "backstops" in e.data} == set(plan.ids)  # what they would do
    assert all(len(flight.mavlink[v]["rx"]) > 50 and len(flight.mavlink[v]["tx"]) > 50 for v in plan.ids)
    # about the last second is lost (the recorder makes chunks durable once a second)
    t_last = max(tr.t_ns[-1] for tr in flight.vehicles.values())
    assert (killed_ns - t_last) / 1e9 < 1.5
