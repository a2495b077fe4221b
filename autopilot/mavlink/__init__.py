"""The autopilot's published MAVLink interface: the project dialect and its codec (``codec``),
the instance port rule (``ports``), the flight-mode table (``modes``) and frame conversions
(``frames``). Ground-station code (``gcs_tools``) may import this package and nothing else of ours.
"""
