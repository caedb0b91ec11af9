"""Drift check: does fjmj still work on the newest releases, without the lock?

Builds a throwaway venv in which uv resolves fjmj's dependencies afresh from pyproject.toml
(not from requirements-lock.txt), installs fjmj into it (not editable, without extras: what
``pip install fjmj`` gives), and runs a smoke
subset there from a folder outside the repository:

- ``fjmj check --fast`` (the analytic model against MuJoCo);
- ``fjmj run paper_2link`` with all four outputs (run.mcap, run.rrd, summary.json, figures/);
- ``fjmj view RUN --save FILE.rrd``;
- ``fjmj bench`` of one suite scenario with one controller;
- Gymnasium's ``check_env`` on ``fjmj/Paper2Link-v0``.

It prints the packages whose resolved version differs from the lock, then one line per step;
for a failing step, the packages that its traceback passes through, with their new and locked
versions: which package broke what. Exit 0 when every step passed, 1 otherwise.

Resolutions (``--resolution``): ``highest`` (default: the newest releases pyproject.toml
allows, what ``pip install fjmj`` gives without the lock), ``lowest-direct`` (the lowest
versions pyproject.toml allows for fjmj's own dependencies: checks the lower bounds), and
``--beyond-caps`` (the newest releases with fjmj's upper bounds lifted: what the next
releases will break, before the caps let users meet it).

Usage: python scripts/upgrade_check.py [--resolution highest|lowest-direct] [--beyond-caps]
       [--keep DIR]   (``make upgrade-check`` runs it with the defaults)
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements-lock.txt"

GYM_CHECK = """
import gymnasium
from gymnasium.utils.env_checker import check_env
import fjmj.envs
env = gymnasium.make("fjmj/Paper2Link-v0", overrides=["run.duration=0.05"])
check_env(env.unwrapped, skip_render_check=True)
print("check_env passed")
"""

#: Prints module -> distributions of the venv (to name the package a traceback passes through).
DISTRIBUTIONS = """
import importlib.metadata as md, json
print(json.dumps({m: d for m, d in md.packages_distributions().items()}))
"""

VERSIONS = """
import importlib.metadata as md, json, re
print(json.dumps({re.sub(r"[-_.]+", "-", d.metadata["Name"]).lower(): d.version
                  for d in md.distributions()}))
"""


def uv() -> str:
    """The uv binary (from the lock, beside this Python), else uv on PATH."""
    try:
        from uv import find_uv_bin

        return find_uv_bin()
    except ImportError:
        found = shutil.which("uv")
        if found is None:
            sys.exit("upgrade_check: uv is not installed (it is in requirements-lock.txt)")
        return found


def caps_lifted(folder: Path) -> Path:
    """An overrides file that replaces each of fjmj's capped requirements by its lower bound
    alone (uv's ``--override``)."""
    import tomllib

    from packaging.requirements import Requirement

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    lines = []
    for text in project["dependencies"]:
        req = Requirement(text)
        lower = [str(s) for s in req.specifier if s.operator in (">=", ">", "==")]
        if len(lower) < len(req.specifier):
            lines.append(f"{req.name}{','.join(lower)}")
    path = folder / "overrides.txt"
    path.write_text("\n".join(lines) + "\n")
    return path


def run(cmd: list[str], *, cwd: Path, env: dict, timeout: float = 900) -> tuple[int, str, float]:
    """(exit code, stdout + stderr, seconds) of `cmd`."""
    start = time.perf_counter()
    try:
        proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                              timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        out = (exc.stdout or "") + (exc.stderr or "")
        return 124, str(out) + f"\n(timed out after {timeout:g} s)", time.perf_counter() - start
    return proc.returncode, proc.stdout + proc.stderr, time.perf_counter() - start


def culprits(output: str, modules: dict[str, list[str]], new: dict[str, str],
             old: dict[str, str]) -> list[str]:
    """The distributions a traceback in `output` passes through (site-packages frames), each
    with its resolved and locked version, changed ones first."""
    seen: list[str] = []
    for top in re.findall(r"site-packages/([A-Za-z0-9_]+)", output):
        for dist in modules.get(top, []):
            name = re.sub(r"[-_.]+", "-", dist).lower()
            if name not in seen and name != "fjmj":
                seen.append(name)
    changed = [n for n in seen if new.get(n) != old.get(n)]
    rest = [n for n in seen if n not in changed]
    return [f"{n} {new.get(n, '?')} (lock {old.get(n, 'none')})" for n in changed + rest]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", default="highest", choices=["highest", "lowest-direct"])
    parser.add_argument("--beyond-caps", action="store_true",
                        help="lift fjmj's upper bounds (the newest releases of everything)")
    parser.add_argument("--keep", default=None, metavar="DIR",
                        help="build the venv and the smoke outputs in DIR and keep them")
    args = parser.parse_args(argv)

    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="fjmj-upgrade-"))
    work.mkdir(parents=True, exist_ok=True)
    venv, out = work / "venv", work / "out"
    shutil.rmtree(venv, ignore_errors=True)
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("VIRTUAL_ENV")}
    env.update(MUJOCO_GL="disable", FJMJ_DEBUG="1", RERUN_ANALYTICS="false")
    python = venv / "bin" / "python"
    try:
        code, text, _ = run([sys.executable, "-m", "venv", "--without-pip", str(venv)],
                            cwd=work, env=env)
        install = [uv(), "pip", "install", "--python", str(python),
                   "--resolution", args.resolution, str(ROOT)]
        if args.beyond_caps:
            install += ["--override", str(caps_lifted(work))]
        if code == 0:
            code, text, _ = run(install, cwd=work, env=env)
        if code != 0:
            print(f"upgrade_check: the venv could not be built (exit {code}):\n{text[-3000:]}")
            return 1
        new = json.loads(subprocess.run([str(python), "-c", VERSIONS], capture_output=True,
                                        text=True, check=True).stdout)
        modules = json.loads(subprocess.run([str(python), "-c", DISTRIBUTIONS],
                                            capture_output=True, text=True, check=True).stdout)
        from fjmj.deps import read_lock

        old = read_lock(LOCK)
        mode = args.resolution + (", upper bounds lifted" if args.beyond_caps else "")
        print(f"resolved without the lock ({mode}); versions that differ from the lock:")
        moved = [(n, new[n], old.get(n, "not in the lock")) for n in sorted(new)
                 if n != "fjmj" and new[n] != old.get(n)]
        for name, version, was in moved:
            print(f"  {name:<28} {version:<14} lock {was}")
        if not moved:
            print("  (none: the lock holds the newest releases)")

        fjmj = str(venv / "bin" / "fjmj")
        suite = out / "suite"
        suite.mkdir()
        shutil.copy(ROOT / "scenarios" / "suite" / "paper_down.toml", suite)
        steps = [
            ("fjmj check --fast", [fjmj, "check", "--fast"], None),
            ("fjmj run paper_2link (all outputs)",
             [fjmj, "run", "paper_2link", "--out", str(out / "run"), "--quiet"],
             ("run.mcap", "run.rrd", "summary.json", "figures")),
            ("fjmj view --save",
             [fjmj, "view", str(out / "run"), "--save", str(out / "saved.rrd")], None),
            ("fjmj bench (paper_down × pd_gravity)",
             [fjmj, "bench", "--suite", str(suite), "--controllers", "pd_gravity",
              "--out", str(out / "bench"), "--quiet"], None),
            ("gymnasium check_env (fjmj/Paper2Link-v0)", [str(python), "-c", GYM_CHECK], None),
        ]
        failed = 0
        print("smoke subset (from a folder outside the repository):")
        for label, cmd, files in steps:
            code, text, seconds = run(cmd, cwd=out, env=env)
            missing = [f for f in files or () if not (out / "run" / f).exists()]
            if code == 0 and not missing:
                print(f"  ok    {label} ({seconds:.0f} s)")
                continue
            failed += 1
            why = f"exit {code}" if code else f"missing {', '.join(missing)}"
            print(f"  FAIL  {label} ({why}, {seconds:.0f} s)")
            last = [line for line in text.strip().splitlines() if line.strip()][-1:]
            for line in last:
                print(f"        {line[:300]}")
            blamed = culprits(text, modules, new, old)
            if blamed:
                print(f"        through: {', '.join(blamed[:6])}")
        print(f"{len(steps) - failed} of {len(steps)} steps passed"
              + (f"; outputs kept in {work}" if args.keep else ""))
        return 0 if failed == 0 else 1
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
