"""The autopilot's MAVLink interface: frame and unit conversions (the dialect comes with the SITL
issue). ``gcs_tools`` may import this package."""
