"""heli-sitl simulator side: helicopter models, disturbances, plant process, scenarios, closed
loop, campaigns and the papers' figures.

May import ``autopilot`` (its controllers for in-process runs, its MAVLink dialect and HIL
protocol), the way a simulation harness hosts the code under test.
"""
