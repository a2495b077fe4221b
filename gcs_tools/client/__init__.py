"""A scripting client for one vehicle, on pymavlink's codec over a ``gcs_tools.link.Link``.

    from gcs_tools.client import Vehicle
    with Vehicle.connect("udpin:0.0.0.0:14540") as v:      # instance 0's API link
        v.arm(); v.takeoff(10.0); v.wait_altitude(10.0, tol_m=0.5, sim_timeout_s=60)
        v.goto_local(20.0, 0.0, -10.0); v.wait_position([20, 0, -10], tol_m=1.0)
        v.return_to_launch(); v.wait_disarmed(sim_timeout_s=180)

Every call is a method of a ``Vehicle`` (no module-level state, so several vehicles can be
flown at once, on one shared link or on one each). Results are typed (``CommandAck``,
``MissionItem`` lists, parameter dicts); failures raise:

* ``CommandRefused``: the autopilot answered a command with a MAV_RESULT other than
  ACCEPTED; carries ``result`` (the MAV_RESULT), its name and the STATUSTEXT reason if one came;
* ``VehicleTimeout`` (a ``TimeoutError``): says what it waited for and for how long;
* ``ParamError`` and ``MissionError``: the parameter or mission protocol refused (with the
  MAV_PARAM_ERROR / MAV_MISSION_RESULT code).

Time: waits on vehicle behaviour count **simulated** time (the vehicle's ``time_boot_ms``), so a
script works the same at any speed factor or in lockstep; a wall-clock guard turns a silent
vehicle into a ``VehicleTimeout`` ("no telemetry for 10 s") instead of a hang. Protocol retries
(command resend, mission and parameter re-requests) run on wall time, as MAVLink's services
define them.

The package, one module per idea: ``vehicle`` (``Vehicle`` and ``connect``), ``connection``
(the vehicle's state and clock, from a tracker thread), ``waits``, ``commands``, ``params``,
``mission_protocol``, ``offboard``, ``results`` (typed results and errors); what messages say
(text, STATUSTEXT, enum names, modes) is ``gcs_tools.messages``'s.
"""

from ..messages import join_statustext, parse_mode
from ..missions import MissionItem
from .connection import CLOCK_HORIZON_S
from .offboard import OffboardStream, attitude_target, position_target, zero_extensions
from .results import (CommandAck, CommandRefused, GcsError, Home, MissionError, ParamError,
                      VehicleTimeout)
from .vehicle import CLOCK_WAIT_S, QUIET_CLOCK_WAIT_S, Vehicle
from .waits import STALL_S

__all__ = [
    "Vehicle", "OffboardStream", "CommandAck", "Home", "MissionItem",
    "GcsError", "VehicleTimeout", "CommandRefused", "ParamError", "MissionError",
    "parse_mode", "join_statustext", "position_target", "attitude_target", "zero_extensions",
    "STALL_S", "CLOCK_WAIT_S", "QUIET_CLOCK_WAIT_S", "CLOCK_HORIZON_S"]
