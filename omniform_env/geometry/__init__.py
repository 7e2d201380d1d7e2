"""Geometry: the paracatadioptric camera (eqs. 1, 2, 12) and unicycle kinematics (eqs. 9-11).

Pure batched functions; imports only :mod:`omniform_env.numerics`.
"""
