"""LIBERO's own scenes in MJX (issue 24): robosuite 1.4's control of the Panda arm, and later the
scenes themselves, as pure JAX functions checked against real LIBERO.

``osc``: robosuite's OSC_POSE arm controller with LIBERO's parameters.
``scene``: a task's scene exported from live LIBERO (MJCF, sidecar, init states) and a C-MuJoCo ``env.step``.
"""
