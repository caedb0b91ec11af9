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


def session_processes(pid: int) -> list[int]:
    """Live processes of the session `pid` leads (started with start_new_session: the workers
    it started), from /proc."""
    from pathlib import Path

    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[3]) == pid and fields[0] != "Z":  # field 6 of stat: the session id
            out.append(int(stat.parent.name))
    return out


def default_sigint() -> None:
    """A subprocess's preexec_fn: SIGINT at its default in the child, as a terminal gives it
    (a test runner started in the background ignores SIGINT, a child inherits that, and fjmj
    keeps an ignored signal ignored)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)
