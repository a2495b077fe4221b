"""The autopilot's MAVLink protocol machines: sans-I/O, over the project dialect's codec."""
