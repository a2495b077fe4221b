"""heli-sitl's ground-station tools: a scripting client (``client``, ``link``, ``messages``),
mission plan files (``missions``), parameter files (``param_files``), the ``heli-gcs`` command
line (``cli``), scenario flights (``scenario_flight``, recorded by ``scenario_record``) and the
Rerun bridge (``rerun_bridge``, ``rerun_layout``).

Imports only ``autopilot.mavlink`` of ours (the interface the autopilot publishes); otherwise
speaks MAVLink.
"""
