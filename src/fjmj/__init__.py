"""fjmj: a MuJoCo physics-in-the-loop benchmark for flexible-joint robot controllers.

Importing the package imports nothing heavy: `RobotParams` and `paper_2link` load
`fjmj.params` (and numpy) on first use, so that the ``fjmj`` console script can fix numpy's
SIMD dispatch before numpy is imported (`fjmj.portable`).
"""

__version__ = "0.1.0"

__all__ = ["RobotParams", "__version__", "paper_2link"]


def __getattr__(name: str):
    if name in ("RobotParams", "paper_2link"):
        from fjmj import params

        return getattr(params, name)
    raise AttributeError(f"module 'fjmj' has no attribute {name!r}")
