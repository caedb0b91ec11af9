"""Command-line front end: a thin argparse layer over functions that the tests call directly."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "disable")


class UserError(Exception):
    """An error the user caused (bad argument, bad file): one line, exit code 2."""


def cmd_check(args: argparse.Namespace) -> int:
    """Run the analytic-vs-MuJoCo cross-check; exit 1 if any check fails."""
    from fjmj import crosscheck

    results = crosscheck.run_all(seed=args.seed, n_random=args.n_random, fast=args.fast)
    if args.json:
        print(json.dumps([r.as_dict() for r in results], indent=2))
    else:
        print(crosscheck.format_table(results))
    return 0 if all(r.passed for r in results) else 1


def _params_from_args(args: argparse.Namespace):
    from fjmj.params import PRESETS

    if args.preset not in PRESETS:
        raise UserError(f"--preset: unknown preset {args.preset!r}; known: {sorted(PRESETS)}")
    try:
        return PRESETS[args.preset](
            mass_distribution=args.mass_distribution,
            zero_angle=args.zero_angle,
            rotor_placement=args.placement,
        )
    except ValueError as exc:
        raise UserError(str(exc)) from None


def cmd_export_model(args: argparse.Namespace) -> int:
    """Write the MJCF of a preset."""
    from fjmj import mjcf

    params = _params_from_args(args)
    if not args.timestep > 0:
        raise UserError(f"--timestep: expected a value > 0 s, got {args.timestep}")
    xml = mjcf.to_xml_string(params, timestep=args.timestep, integrator=args.integrator)
    if args.output in (None, "-"):
        sys.stdout.write(xml)
    else:
        Path(args.output).write_text(xml)
        print(f"wrote {args.output}", file=sys.stderr)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser for every verb."""
    from fjmj import mjcf
    from fjmj.params import MASS_DISTRIBUTIONS, ROTOR_PLACEMENTS, ZERO_ANGLES

    parser = argparse.ArgumentParser(prog="fjmj", description=__doc__)
    sub = parser.add_subparsers(dest="verb", required=True)

    p = sub.add_parser("check", help="cross-check the analytic model against MuJoCo")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--seed", type=int, default=0, help="seed of the random arms and states")
    p.add_argument("--n-random", type=int, default=6, choices=range(0, 8), metavar="0..7",
                   help="how many random arms (distinct n in 1..7)")
    p.add_argument("--fast", action="store_true", help="shorter rollouts")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("export-model", help="write the MJCF for a preset or a scenario")
    p.add_argument("--preset", default="paper_2link")
    p.add_argument("--placement", default="reduced", choices=ROTOR_PLACEMENTS)
    p.add_argument("--zero-angle", default="down", choices=ZERO_ANGLES)
    p.add_argument("--mass-distribution", default="point", choices=MASS_DISTRIBUTIONS)
    p.add_argument("--timestep", type=float, default=mjcf.DEFAULT_TIMESTEP, help="s")
    p.add_argument("--integrator", default="RK4", choices=mjcf.INTEGRATORS)
    p.add_argument("-o", "--output", default=None, help="output file (default: stdout)")
    p.set_defaults(func=cmd_export_model)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``fjmj`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except UserError as exc:
        print(f"fjmj {args.verb}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"fjmj {args.verb}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
