"""heli-sitl simulator side: helicopter models, disturbances, plant, scenarios, closed loop.

May import ``autopilot`` (its controllers for in-process runs, later its MAVLink dialect), the
way a simulation harness hosts the code under test.
"""
