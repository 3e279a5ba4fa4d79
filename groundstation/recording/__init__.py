"""MCAP plan files and flight recordings (docs/recording.md); Foxglove opens both as they are.

- ``plan_file``: ``write_plan_mcap`` / ``read_plan_mcap``;
- ``flight_file``: ``FlightRecorder`` (crash-safe) / ``read_flight`` (tolerates a cut-off end);
- ``foxglove``: the Foxglove messages both build (and anything streaming the same topics);
- ``schemas``: the JSON schemas embedded in the files;
- ``mcap_io``: the one place the ``mcap`` library is used;
- ``live``: ``LiveServer``, the same topics served live to Foxglove (imported on its own, so
  loading a recording never loads foxglove-sdk).
"""

from groundstation.recording.flight_file import Flight, FlightEvent, FlightRecorder, VehicleTrack, read_flight
from groundstation.recording.plan_file import read_plan_mcap, write_plan_mcap
from groundstation.recording.schemas import EVENT_KINDS, SCHEMAS

__all__ = [
    "EVENT_KINDS",
    "SCHEMAS",
    "Flight",
    "FlightEvent",
    "FlightRecorder",
    "VehicleTrack",
    "read_flight",
    "read_plan_mcap",
    "write_plan_mcap",
]
