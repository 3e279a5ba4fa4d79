"""The autopilot dialects are chosen in one place, and each names its own DESIGN.md ports and options."""

from __future__ import annotations

import pytest

from groundstation.errors import InputError
from groundstation.sim.ardupilot import ArduCopter
from groundstation.sim.dialects import FIRMWARES, firmware_for
from groundstation.sim.fleet import SimFleet, sim_command
from groundstation.sim.px4 import Px4


def test_gs_sim_autopilot_names_pick_the_dialects_and_any_other_name_is_refused():
    assert firmware_for("px4") is Px4 and firmware_for("ardupilot") is ArduCopter
    assert sorted(FIRMWARES) == ["ardupilot", "px4"]
    with pytest.raises(InputError, match=r"autopilot: expected one of \['ardupilot', 'px4'\], got 'betaflight'"):
        SimFleet(None, vehicles=1, autopilot="betaflight")


def test_each_dialect_names_the_ports_of_its_sitl():
    # DESIGN.md: PX4 vehicle k on UDP 14540+k, ArduPilot vehicle k on TCP 5760+10k
    assert Px4.endpoint_urls("127.0.0.1", 3) == ("udpin:127.0.0.1:14543", "udpin://0.0.0.0:14543")
    assert Px4.endpoint_urls("127.0.0.7", 0) == ("udpin:127.0.0.7:14540", "udpin://127.0.0.7:14540")
    assert ArduCopter.endpoint_urls("127.0.0.1", 2) == ("tcp:127.0.0.1:5780", "tcpout://127.0.0.1:5780")


def test_only_the_ardupilot_dialect_has_a_gcs_failsafe_option():
    assert ArduCopter.gcs_failsafe_params(2.5) == {"FS_GCS_TIMEOUT": 2.5}
    assert ArduCopter.gcs_failsafe_params(0) == {"FS_GCS_ENABLE": 0}
    with pytest.raises(InputError, match="only the ardupilot dialect has a GCS failsafe"):
        sim_command(None, autopilot="px4", vehicles=1, gcs_failsafe_s=2.0)


def test_each_dialect_models_its_own_parameters_by_their_real_names():
    assert {"COM_OF_LOSS_T", "NAV_DLL_ACT", "MIS_TAKEOFF_ALT"} <= set(Px4.PARAMS)
    assert {"FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "WPNAV_SPEED_UP"} <= set(ArduCopter.PARAMS)
    assert not set(Px4.PARAMS) & set(ArduCopter.PARAMS)
    with pytest.raises(InputError, match="param COM_OF_LOSS_T: not a ardupilot parameter the sim models"):
        SimFleet(None, vehicles=1, autopilot="ardupilot", params={"COM_OF_LOSS_T": 0.5})
