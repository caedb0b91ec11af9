"""Episodes written as ``fjmj run`` writes a run: `RecordEpisode` (run.mcap and run.rrd)."""

from __future__ import annotations

from pathlib import Path

import gymnasium

from fjmj.envs.core import EnvCore, EnvError
from fjmj.recording.writer import WRITERS

#: What an episode can be written as (the recordings of `fjmj run`).
OUTPUTS = tuple(WRITERS)


class RecordEpisode(gymnasium.Wrapper):
    """Writes every episode of an `FjmjEnv` into ``out_dir/episode-NNNNNN/`` (from 000000):
    ``run.mcap`` and ``run.rrd``, the files of ``fjmj run``, so ``fjmj view FOLDER`` and
    ``fjmj plot FOLDER`` open them.

    An episode is written when it terminates or is truncated, and one left running when
    reset() or close() is called is written with status "interrupted". The arrays are the
    episode's `RunResult` (`EnvCore.result`: those of ``fjmj run`` without the controller's
    diag/*), each file is written under a temporary name and renamed, and the MCAP's metadata
    are a run's (scenario text and overrides with run.seed = the episode's seed, MJCF,
    versions, result) with ``fjmj.run`` "controller" set to `policy` and an ``fjmj.env``
    record (episode number, seed, the reward weights).

    Args:
        env: an `FjmjEnv` or a wrapper of one.
        out_dir: the folder (created); it must not hold an ``episode-*`` entry already (no
            file of an earlier recording survives or mixes with this one).
        outputs: a subset of ("mcap", "rrd").
        policy: what acted, for the metadata (e.g. "ppo", "paper").

    Attributes:
        written: the episode folders written so far, in order.

    Raises:
        EnvError: an env that is not an fjmj environment, an out_dir with episodes in it, or
            bad outputs.
    """

    def __init__(self, env: gymnasium.Env, out_dir: str | Path, *,
                 outputs: tuple[str, ...] = OUTPUTS, policy: str = "policy") -> None:
        super().__init__(env)
        core = getattr(env.unwrapped, "core", None)
        if not isinstance(core, EnvCore):
            raise EnvError(f"RecordEpisode: expected an fjmj environment, got "
                           f"{type(env.unwrapped).__name__}")
        if isinstance(outputs, str) or not outputs or any(o not in OUTPUTS for o in outputs):
            raise EnvError(f"outputs: expected a non-empty subset of {OUTPUTS}, got {outputs!r}")
        self.out_dir = Path(out_dir)
        if self.out_dir.exists() and not self.out_dir.is_dir():
            raise EnvError(f"{self.out_dir}: expected a folder, got a file")
        old = sorted(self.out_dir.glob("episode-*")) if self.out_dir.is_dir() else []
        if old:
            raise EnvError(f"{self.out_dir}: already holds {old[0].name} of another recording;"
                           " give an empty or new folder")
        self._core, self.outputs, self.policy = core, tuple(outputs), policy
        self.written: list[Path] = []
        self._pending = False  # an episode started and not yet written

    def reset(self, **kwargs):
        """Write the running episode (as interrupted), if any; then reset."""
        self._flush()
        out = self.env.reset(**kwargs)
        self._pending = True
        return out

    def step(self, action):
        """Step; write the episode when it ends."""
        out = self.env.step(action)
        if out[2] or out[3]:
            self._flush()
        return out

    def close(self):
        """Write the running episode (as interrupted), if any; then close."""
        self._flush()
        super().close()

    def _flush(self) -> None:
        if self._pending:
            self._pending = False
            folder = self.out_dir / f"episode-{len(self.written):06d}"
            write_episode(self._core, folder, outputs=self.outputs, policy=self.policy,
                          episode=len(self.written))
            self.written.append(folder)


def write_episode(core: EnvCore, out: Path, *, outputs: tuple[str, ...], policy: str,
                  episode: int) -> None:
    """Write `core`'s current episode into the folder `out` as ``fjmj run`` writes a run.

    Raises:
        EnvError: a file could not be written (a full disk, a read-only folder): one line;
            the episode's folder is removed, so that it neither passes for a recorded episode
            nor blocks a later recording into `out_dir`.
    """
    import shutil

    from fjmj.errors import storage_message

    made = not out.exists()
    try:
        _write_episode(core, out, outputs=outputs, policy=policy, episode=episode)
    except OSError as exc:
        if made:
            shutil.rmtree(out, ignore_errors=True)
        why = storage_message(exc) or f"cannot write {out}: {exc.strerror or exc}"
        raise EnvError(f"RecordEpisode: episode {episode}: {why}") from None


def _write_episode(core: EnvCore, out: Path, *, outputs: tuple[str, ...], policy: str,
                   episode: int) -> None:
    from fjmj import pipeline

    records = {"fjmj.run": {"controller": policy},
               "fjmj.env": {"episode": str(episode), "seed": str(core.episode_scenario.run.seed),
                            "tracking_weight": repr(core.tracking_weight),
                            "control_weight": repr(core.control_weight),
                            "normalize_actions": str(core.normalize).lower()}}
    pipeline.write(core.episode_scenario, core.result(), out, outputs=outputs, records=records)
