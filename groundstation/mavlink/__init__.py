"""The real MAVLink edge: links and signing, the autopilot dialects, the flight as phases,
telemetry into vehicle state, the setpoint stream, the MAVSDK backend (docs/architecture.md).

pymavlink is imported through ``groundstation.wire`` (MAVLink 2 everywhere).
"""
