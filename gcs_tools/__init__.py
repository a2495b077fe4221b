"""heli-sitl ground-station tools (scripting client, command line, Rerun bridge): to come.

Imports only ``autopilot.mavlink`` of ours; otherwise speaks MAVLink.
"""
