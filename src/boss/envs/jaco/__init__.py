"""The MuJoCo Jaco kitchen (``boss/JacoKitchen-v0``): the paper's table-top robot experiment.

Off-screen rendering defaults to EGL (``MUJOCO_GL``, set by importing :mod:`boss`), which needs
no display; it must be chosen before mujoco is imported.
"""
