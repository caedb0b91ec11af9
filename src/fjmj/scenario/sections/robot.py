"""``[robot]``: a preset, or preset = "custom" with every per-joint parameter given."""

from __future__ import annotations

from typing import Any

import numpy as np

from fjmj.params import MASS_DISTRIBUTIONS, PRESETS, ROTOR_PLACEMENTS, ZERO_ANGLES, RobotParams
from fjmj.scenario.toml import Table, error

#: The per-joint parameters a preset lets a scenario (or --set, or a sweep) override.
PRESET_OVERRIDES = ("mass", "length", "stiffness", "rotor_inertia", "rotor_damping",
                    "link_damping", "rotor_mass")


def parse(table: Table) -> RobotParams:
    """[robot]: a preset (its own defaults for the keys not given, any of PRESET_OVERRIDES and
    gravity overridable) or preset = "custom"; either may add the per-joint non-idealities
    rotor_frictionloss and stiffness_cubic.

    Raises:
        ScenarioError: a bad key or value, or parameters `RobotParams` refuses.
    """
    preset = table.string("preset", "paper_2link", choices=[*sorted(PRESETS), "custom"])
    custom = preset == "custom"
    # A preset keeps its own default for a key the file leaves out ("custom": the loader's).
    shape = {key: table.string(key, default, choices=choices)
             for key, default, choices in (("mass_distribution", "point", MASS_DISTRIBUTIONS),
                                           ("zero_angle", "down", ZERO_ANGLES),
                                           ("rotor_placement", "reduced", ROTOR_PLACEMENTS))
             if custom or table.has(key)}
    nonideal = {key: table.numbers(key) for key in ("rotor_frictionloss", "stiffness_cubic")
                if table.has(key)}
    if not custom:
        # A preset's per-joint parameters may be overridden one by one (e.g. a sweep over K).
        changed = {key: table.numbers(key) for key in PRESET_OVERRIDES if table.has(key)}
        if table.has("gravity"):
            changed["gravity"] = table.number("gravity", low=0.0)
        table.finish()
        try:
            params = PRESETS[preset](**shape)
            changed.update(nonideal)
            changed = {k: v if k == "gravity" or np.ndim(v) else np.full(params.n, float(v))
                       for k, v in changed.items()}  # a number sets every joint
            return params.replace(**changed) if changed else params
        except ValueError as exc:
            raise error(table.file, "robot", str(exc), sep=".") from None
    kw: dict[str, Any] = dict(nonideal)
    for key in ("mass", "length", "stiffness", "rotor_inertia", "rotor_damping"):
        if not table.has(key):
            raise table.error(key, "a list of per-joint numbers (required for preset 'custom')")
        kw[key] = table.numbers(key)
    for key in ("com", "inertia", "link_damping", "rotor_mass"):
        if table.has(key):
            kw[key] = table.numbers(key)
    kw["gravity"] = table.number("gravity", 9.8, low=0.0)
    table.finish()
    try:
        return RobotParams(**shape, **kw)
    except ValueError as exc:
        raise error(table.file, "robot", str(exc), sep=".") from None
