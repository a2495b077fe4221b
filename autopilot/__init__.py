"""heli-sitl flight software: controllers, guidance and (later) the MAVLink node.

Imports nothing else of ours: flight software never knows it is simulated.
"""
