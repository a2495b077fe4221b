"""Numbers of the autopilot's MAVLink interface that the generated dialect does not hold, each
defined once and imported by the autopilot and by ground tools.

* ``ARM_FORCE_MAGIC``: MAV_CMD_COMPONENT_ARM_DISARM param2 that forces arming or disarming
  past the checks (common.xml's COMPONENT_ARM_DISARM, 21196, as PX4 and ArduPilot read it).
* ``SPEED_MAX_MPS``: the largest speed this vehicle accepts in a command (offboard velocity
  setpoints, streamed references, DO_CHANGE_SPEED): beyond it a command is refused, not
  clipped (OURS: well above any helicopter here, so only junk or a unit error meets it).
* ``IDENTITIES``: the flight-stack identities a vehicle can present (``--identity``; what each
  means on the wire: ``modes.AUTOPILOT_FIELD`` and ``modes.custom_mode``). Here, with no
  import, so that the launcher's ``--help`` loads no dialect.
"""

ARM_FORCE_MAGIC = 21196
SPEED_MAX_MPS = 50.0
IDENTITIES = ("generic", "px4", "ardupilot")
