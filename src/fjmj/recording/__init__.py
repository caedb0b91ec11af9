"""Recordings of runs: MCAP for Foxglove (crash-safe, lossless) and Rerun, and reading them back.

`load(path)` reads an MCAP back into a `RunResult` plus the file's metadata; `recover` turns a
killed run's partial MCAP into a valid, indexed one. See docs/recording.md for every topic.
"""

from fjmj.recording.mcap.reader import Recording, load, recover

__all__ = ["Recording", "load", "recover"]
