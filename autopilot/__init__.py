"""heli-sitl flight software: controllers, guidance, the MAVLink protocol and the node that runs them.

Imports nothing else of ours: flight software never knows it is simulated. ``autopilot.mavlink``
is the published part (dialect, codec, frames, ports, scenario files) that the simulator and the
ground tools may use; every other module is the autopilot's own.
"""
