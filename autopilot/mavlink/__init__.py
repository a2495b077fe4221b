"""The autopilot's published MAVLink interface: the project dialect and its codec (``codec``),
the instance port rule (``ports``), the flight-mode table (``modes``), frame conversions
(``frames``), the interface's numbers the dialect lacks (``conventions``), the mission plan's
item and rules (``mission_plan``), signing (``signing``), the scenario files and signals a
ground station streams (``scenario_file``, ``signals``, with their data checks ``spec_check``),
the fast framing of the two HIL messages (``framing``) and the one atomic file writer
(``files``).
Ground-station code (``gcs_tools``) may import this package and nothing else of ours.
"""
