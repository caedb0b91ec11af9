"""Shared fixtures: headless MuJoCo, hypothesis profile, small helpers."""

import os

from fjmj import portable

# The same numpy kernels as the `fjmj` console script and its workers (fjmj.portable), so that
# a run in this process and one in a `fjmj` subprocess give the same bits.
assert portable.pin_dispatch(), "numpy was imported before tests/conftest.py"

os.environ.setdefault("MUJOCO_GL", "disable")

from hypothesis import settings  # noqa: E402

settings.register_profile("fjmj", max_examples=25, deadline=None)
settings.load_profile("fjmj")

EPS = 2.220446049250313e-16
