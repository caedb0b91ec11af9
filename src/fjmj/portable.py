"""Portable bits: numpy's SIMD dispatch held at its baseline in fjmj's own processes.

numpy picks its kernels at run time by the CPU's features (x86-64 levels X86_V3 for AVX2 and
X86_V4 for AVX-512), and some give other last bits: on the development machine (AVX-512),
turning them off moved a leaderboard run's metrics by up to 2e-13 relative. The ``fjmj``
console script (and so every worker process it starts, which inherits the environment)
therefore asks numpy for its X86_V2 baseline kernels through ``NPY_DISABLE_CPU_FEATURES``,
which numpy reads once, when it is imported. A user's own setting of that variable wins, and a
process that imported numpy before fjmj keeps its dispatch: its results may differ from the
committed tables in the last digits (within `TOLERANCE`). numba's compiled loops and MuJoCo's
C code do not depend on these features (numba's default host code and ``NUMBA_CPU_NAME=generic``
gave the same bits).
"""

from __future__ import annotations

import os
import sys

#: The features turned off: every dispatch target numpy 2.4 has above its X86_V2 baseline.
DISABLED = "X86_V3 X86_V4 AVX512_ICL AVX512_SPR"
#: Relative difference the committed tables are reproducible to where the dispatch differs.
TOLERANCE = 1e-9


def pin_dispatch() -> bool:
    """Ask numpy for its baseline kernels, unless numpy is imported already or the user set
    ``NPY_DISABLE_CPU_FEATURES``; whether numpy will use them."""
    if "numpy" in sys.modules:
        return os.environ.get("NPY_DISABLE_CPU_FEATURES") == DISABLED
    os.environ.setdefault("NPY_DISABLE_CPU_FEATURES", DISABLED)
    return os.environ["NPY_DISABLE_CPU_FEATURES"] == DISABLED
