"""fjmj: a MuJoCo physics-in-the-loop benchmark for flexible-joint robot controllers."""

from fjmj.params import RobotParams, paper_2link

__version__ = "0.1.0"

__all__ = ["RobotParams", "__version__", "paper_2link"]
