"""Shared fixtures: headless MuJoCo, hypothesis profile, small helpers."""

import os

os.environ.setdefault("MUJOCO_GL", "disable")

from hypothesis import settings

settings.register_profile("fjmj", max_examples=25, deadline=None)
settings.load_profile("fjmj")

EPS = 2.220446049250313e-16
