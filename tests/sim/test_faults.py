"""Fault injection (loss, latency, silence, duplicates, reordering, latency spikes) and what the
vehicles do about a lost ground station."""

from __future__ import annotations

import random
import socket
import time

import pytest
from support.sim_station import HOST, ML, Gcs, Sim, indices, mission

from groundstation.errors import InputError
from groundstation.sim.ardupilot import AC_GUIDED, AC_LAND
from groundstation.sim.faults import LinkFaults, LinkShape
from groundstation.sim.types import FleetStats


def test_twenty_percent_loss_still_delivers_heartbeats_and_most_telemetry():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="px4", instance_base=k, loss=0.2, seed=3) as fleet:
        gcs = Gcs(fleet, wait_heartbeat=False)
        gcs.wait(None)
        for _ in range(10):  # commands and acks are lost too: retry like a ground station would
            gcs.conn.mav.command_long_send(
                gcs.target, 1, ML.MAV_CMD_SET_MESSAGE_INTERVAL, 0, ML.MAVLINK_MSG_ID_HEARTBEAT, 100_000, 0, 0, 0, 0, 0
            )
            if gcs.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2) is not None:
                break
        t0 = time.monotonic()
        gcs.seen.clear()
        while time.monotonic() - t0 < 1.5:
            gcs.recv(timeout=0.1)
        # 1.5 s of 10 Hz heartbeats and 30 Hz positions, 80 % of them arriving
        assert 7 <= gcs.seen.get("HEARTBEAT", 0) <= 15, gcs.seen
        assert 27 <= gcs.seen.get("LOCAL_POSITION_NED", 0) <= 44, gcs.seen
        assert fleet.stats.packets_dropped_out > 0 and fleet.stats.messages_dropped_in >= 0
        gcs.close()


def test_latency_delays_both_directions():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="px4", instance_base=k, latency_ms=150) as fleet:
        gcs = Gcs(fleet)
        t0 = time.monotonic()
        gcs.command(ML.MAV_CMD_REQUEST_MESSAGE, ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert 0.28 < time.monotonic() - t0 < 0.6
        gcs.close()


def test_silence_after_start_stops_all_output():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="px4", instance_base=k, silence=["uav1@start+0.6"]) as fleet:
        gcs = Gcs(fleet)
        assert time.monotonic() - fleet.start_time < 0.6
        time.sleep(max(0.0, 0.65 - (time.monotonic() - fleet.start_time)))
        while gcs.recv(timeout=0.05) is not None:  # what was already on its way
            pass
        assert gcs.recv(timeout=0.8) is None
        assert fleet.snapshot()[0].link_down
        gcs.close()


def test_silence_after_arming_keeps_the_vehicle_flying_on_its_own():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="ardupilot", instance_base=k, ekf_delay_s=0, silence=["uav1@0.5"]) as fleet:
        gcs = Gcs(fleet)
        gcs.command(ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AC_GUIDED)
        gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        gcs.command(ML.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0)
        time.sleep(0.6)
        while gcs.recv(timeout=0.05) is not None:
            pass
        assert gcs.recv(timeout=1.0) is None
        truth = fleet.snapshot()[0]
        assert truth.link_down and truth.armed and truth.position_enu_m[2] > 0.3  # still climbing
        gcs.close()


def test_ardupilot_gcs_failsafe_lands_when_the_ground_station_heartbeat_stops():
    k = indices()
    with Sim(
        mission([0, 0, 1]), autopilot="ardupilot", instance_base=k, ekf_delay_s=0, params={"FS_GCS_TIMEOUT": 1.0}
    ) as fleet:
        gcs = Gcs(fleet)
        gcs.send_heartbeat()
        gcs.command(ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AC_GUIDED)
        gcs.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        gcs.command(ML.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.0)
        deadline = time.monotonic() + 2.0
        while fleet.snapshot()[0].position_enu_m[2] < 0.3 and time.monotonic() < deadline:
            gcs.send_heartbeat()  # 20 Hz, a lot more than it needs
            time.sleep(0.05)
        gcs.send_heartbeat()
        t_quiet = time.monotonic()
        gcs.wait("STATUSTEXT", lambda m: m.text == "GCS Failsafe", timeout=2.0)
        assert 0.95 < time.monotonic() - t_quiet < 1.2
        hb = gcs.fresh_heartbeat()
        assert hb.custom_mode == AC_LAND and hb.system_status == ML.MAV_STATE_CRITICAL
        gcs.close()


# --- duplicates, reordering, latency spikes ----------------------------------------------------


class _Link:
    DATAGRAMS = True

    def __init__(self, log: list, clock: list):
        self.log, self.clock = log, clock

    def queue(self, buf: bytes) -> None:
        self.log.append((self.clock[0], buf))


class _Vehicle:
    def __init__(self, row: int, link: _Link):
        self.row, self.link, self.link_down = row, link, False


def _shaped_run(seed: int, shape: LinkShape, n: int = 2000, step_s: float = 0.01) -> list[tuple[float, bytes]]:
    """``n`` numbered messages sent by one vehicle every ``step_s`` (a scripted clock); what leaves, when."""
    log: list = []
    clock = [0.0]
    faults = LinkFaults(loss=0.0, latency_s=0.0, rng=random.Random(seed), stats=FleetStats(), log=None)
    faults.set_shape(shape, random.Random(f"{seed}:shape"))
    v = _Vehicle(0, _Link(log, clock))
    for k in range(n + 100):
        clock[0] = now = k * step_s
        faults.release_due(now, lambda *a: None)
        if k < n:
            faults.outbound(v, k.to_bytes(4, "little"), now)
    return log


def test_shaping_is_seeded_and_deterministic():
    shape = LinkShape(duplicate=0.05, reorder=0.05, spike_ms=300, spike_rate_hz=0.5)
    a, b, c = _shaped_run(1, shape), _shaped_run(1, shape), _shaped_run(2, shape)
    assert a == b and a != c


def test_duplicates_reordering_and_spikes_do_what_they_say():
    n = 2000
    log = _shaped_run(3, LinkShape(duplicate=0.05, reorder=0.05, spike_ms=300, spike_rate_hz=0.5), n)
    ids = [int.from_bytes(buf, "little") for _, buf in log]
    sent_at = {k: k * 0.01 for k in range(n)}
    assert set(ids) == set(range(n))  # nothing lost
    dups = len(ids) - n
    assert 0.03 * n < dups < 0.07 * n
    late = sum(1 for i in range(1, len(ids)) if ids[i] < ids[i - 1] and ids[i] != ids[i - 1])
    assert late > 0.02 * n  # overtaken by later messages
    delays = [t - sent_at[k] for (t, _), k in zip(log, ids)]
    assert max(delays) <= 0.3 + 0.06 + 0.01 + 1e-9  # a spike, plus a reorder hold, plus a duplicate's gap
    stalled = [d for d in delays if d > 0.2]
    assert stalled, "no latency spike in 20 s at 0.5 Hz"


def test_without_shaping_the_loss_draws_and_timing_are_unchanged():
    """The new faults draw from their own generator: ``--loss`` with the same seed loses the same messages."""
    kept = []
    for shape in (LinkShape(), LinkShape(duplicate=0.1)):
        log: list = []
        clock = [0.0]
        faults = LinkFaults(loss=0.2, latency_s=0.0, rng=random.Random(5), stats=FleetStats(), log=None)
        faults.set_shape(shape, random.Random("5:shape"))
        v = _Vehicle(0, _Link(log, clock))
        for k in range(500):
            clock[0] = k * 0.01
            faults.release_due(clock[0], lambda *a: None)
            faults.outbound(v, k.to_bytes(4, "little"), clock[0])
        for k in range(500, 520):
            clock[0] = k * 0.01
            faults.release_due(clock[0], lambda *a: None)
        kept.append(sorted({int.from_bytes(b, "little") for _, b in log}))
        if not shape:
            assert all(t == int.from_bytes(b, "little") * 0.01 for t, b in log)  # no delay at all
    assert kept[0] == kept[1]


def _listen(fleet, seconds: float) -> list[tuple[float, int, str]]:
    """(arrival, seq, type) of every message the first vehicle sends, on its udpin port, for ``seconds``."""
    port = int(fleet.endpoints()[0].url.rsplit(":", 1)[1])
    parser = ML.MAVLink(None)
    parser.robust_parsing = True
    out = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((HOST, port))
        s.settimeout(0.05)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                data, _ = s.recvfrom(65536)
            except TimeoutError:
                continue
            t = time.monotonic()
            for m in parser.parse_buffer(data) or ():
                if m.get_type() != "BAD_DATA":
                    out.append((t, m.get_seq(), m.get_type()))
    return out


def test_duplicated_and_reordered_datagrams_reach_the_ground_station_over_udp():
    k = indices()
    with Sim(mission([0, 0, 1]), autopilot="px4", instance_base=k, shape=LinkShape(duplicate=0.2, reorder=0.2)) as f:
        got = _listen(f, 2.0)
        counts = dict(f.faults.counts)
    seqs = [s for _, s, _ in got]
    assert len(seqs) > 100
    # a copy arrives one physics step after its original, so other messages may come between:
    # count a sequence number seen again among the last 64 arrivals (a wrap needs 256 new ones)
    repeats = sum(1 for i, s in enumerate(seqs) if s in seqs[max(0, i - 64) : i])
    backwards = sum(1 for a, b in zip(seqs, seqs[1:]) if 0 < (a - b) % 256 < 128)
    assert repeats > 0.05 * len(seqs) and backwards > 0.05 * len(seqs)
    assert counts["duplicated"] > 0 and counts["reordered"] > 0


def test_latency_spikes_stall_the_link_then_deliver_in_order():
    k = indices()
    with Sim(
        mission([0, 0, 1]), autopilot="px4", instance_base=k, shape=LinkShape(spike_ms=300, spike_rate_hz=1.0)
    ) as f:
        got = _listen(f, 4.0)
        spikes = f.faults.counts["spikes"]
    times = [t for t, _, _ in got]
    gaps = [b - a for a, b in zip(times, times[1:])]
    assert spikes >= 1 and max(gaps) > 0.25 and max(gaps) < 0.4, (spikes, max(gaps))
    seqs = [s for _, s, _ in got]
    assert all((b - a) % 256 < 128 for a, b in zip(seqs, seqs[1:]))  # in order: a stall, not a shuffle


def test_bad_shaping_options_are_input_errors():
    for kw in ({"duplicate": 1.0}, {"reorder": -0.1}, {"spike_ms": -1.0}, {"spike_rate_hz": 0.0}):
        with pytest.raises(InputError):
            LinkShape(**kw)
