"""groundstation: plan collision-free trajectories for a drone fleet and fly them over MAVLink."""

__version__ = "0.1.0"
