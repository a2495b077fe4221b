"""The autopilot's published MAVLink interface: the project dialect and its codec (``codec``),
the instance port rule (``ports``), the flight-mode table (``modes``), frame conversions
(``frames``) and the interface's numbers the dialect lacks (``conventions``). Ground-station
code (``gcs_tools``) may import this package and nothing else of ours.
"""
