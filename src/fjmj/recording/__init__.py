"""Recordings of runs: MCAP for Foxglove (crash-safe, lossless) and Rerun, and reading them back.

`load(path)` reads an MCAP back into a `RunResult` plus the file's metadata; `recover` turns a
killed run's partial MCAP into a valid, indexed one. See docs/recording.md for every topic.
The formats are `writer.WRITERS`; the reader (and the MCAP stack it needs) is imported on the
first use of these names, so that `fjmj.recording.writer` and `columns` import light.
"""

__all__ = ["Recording", "load", "recover"]


def __getattr__(name: str):
    if name in __all__:
        from fjmj.recording.mcap import reader

        return getattr(reader, name)
    raise AttributeError(f"module 'fjmj.recording' has no attribute {name!r}")
