"""PyBullet scenes, sensors, robots, the safety monitor and the simulated teleoperators.

This is the only package that imports pybullet; every call passes ``physicsClientId``.
"""
