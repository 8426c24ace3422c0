"""The simulation: robots loaded by MuJoCo and Pinocchio, the plant, the controller and the control cycle.

Imports only :mod:`atls.core` below it.
"""
