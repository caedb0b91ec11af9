"""A scenario loaded from its file, text or parsed document: the overrides applied, then the
sections parsed in the order their values are needed (the robot's n, the plant's timestep,
the run's control rate), each followed by the checks that use it.

Sections that are one dataclass (``[plant]``, ``[run]``, ``[record]``, ``[metrics]``,
``[model_error]``) or one variant of a registry (``[reference]``, ``[constraints]``) are read
by `fields`; the others have a module in `sections`.
"""

from __future__ import annotations

from pathlib import Path

from fjmj.constraints import CONSTRAINTS
from fjmj.controllers import ControllerSpec, plugins
from fjmj.model_error import ModelErrorSpec
from fjmj.references import REFERENCES
from fjmj.scenario.checks import (
    check_control_period,
    check_mass_matrix,
    check_plant_kind,
    check_run_duration,
    check_timestep_stable,
    checked_model,
)
from fjmj.scenario.fields import read_keys, read_section, read_variant
from fjmj.scenario.model import MetricsConfig, PlantConfig, RecordConfig, RunConfig, Scenario
from fjmj.scenario.model_cache import CHECKED_MODELS
from fjmj.scenario.overrides import apply_override
from fjmj.scenario.sections import controller, disturbance, episodes, robot, sensors
from fjmj.scenario.toml import ScenarioError, Table, check_depth, parse_toml, read_text, shown


def parse_scenario(data: dict, *, file: str = "<scenario>", text: str = "",
                   plugin: tuple[str, ControllerSpec] | None = None,
                   overrides: tuple[str, ...] = (), source: str | None = None,
                   controller_table: dict | None = None) -> Scenario:
    """Scenario from an already-parsed TOML document.

    Args:
        data: the document (as `tomllib` returns it, overrides applied).
        file: names the file in errors (and is the scenario's source unless `source` is given).
        text: the TOML text as read.
        plugin: a command-line controller (its path and spec).
        overrides: the --set assignments applied to `data`.
        source: the path the scenario was read from (default `file`).
        controller_table: the [controller] table that replaced the file's in `data`, if one
            did (kept as `Scenario.controller_table`).

    Raises:
        ScenarioError: any bad key or value, as one line naming `file` and the key.
    """
    source = file if source is None else source
    file = shown(file)
    check_depth(data, file)
    root = Table(data, "", file)
    params = robot.parse(root.table("robot"))
    n = params.n
    check_mass_matrix(params, file)
    plant = read_section(root.table("plant"), PlantConfig, n=n)
    check_plant_kind(plant.kind, plant.integrator, file, "")
    check_timestep_stable(params, plant.timestep, root)
    reference = read_variant(root.table("reference", required=True), REFERENCES, n)
    joint_parts, tip_parts = disturbance.parse(root, n)
    constraints = read_variant(root.table("constraints", required=True), CONSTRAINTS, n)
    controller_kind, spec, gains = controller.parse(root.table("controller"), n, plugin)
    model_error = read_keys(root.table("model_error"), ModelErrorSpec, n, "[model_error]")
    run = read_section(root.table("run"), RunConfig, n=n, timestep=plant.timestep)
    check_control_period(run.control_period, plant.timestep, root)
    check_run_duration(run.duration, run.control_period, n, root)
    sensor_model = sensors.parse(root.table("sensors"), n, run.seed)
    record = read_section(root.table("record"), RecordConfig,
                          control_rate=1.0 / run.control_period)
    metrics = read_section(root.table("metrics"), MetricsConfig)
    episodes_config = episodes.parse(root.table("episodes"))
    root.finish()
    scen = Scenario(name=Path(source).stem, source=source, text=text, params=params,
                    plant=plant, reference=reference, disturbances=joint_parts,
                    tip_forces=tip_parts, constraints=constraints,
                    controller_kind=controller_kind, controller_spec=spec, gains=gains,
                    run=run, sensors=sensor_model, record=record, model_error=model_error,
                    metrics=metrics, overrides=tuple(overrides),
                    controller_table=controller_table, episodes=episodes_config)
    if plant.kind == "mujoco":
        CHECKED_MODELS.put(scen.mjcf_xml(), checked_model(scen.mjcf_xml(), file))
    return scen


def load_scenario(path: str | Path, *, overrides: list[str] | tuple[str, ...] = (),
                  controller: dict | None = None, plugin: str | None = None) -> Scenario:
    """Read, override and validate a scenario file; raises `ScenarioError` (one line).

    Args:
        path: the TOML file, or the name of a shipped scenario (``paper_2link``,
            ``suite/arm3``; `fjmj.data.find`) where no such file exists.
        overrides: ``key=value`` assignments applied after `controller` (see `apply_override`).
        controller: a ``[controller]`` table that replaces the file's (how `fjmj bench` puts
            its controllers on a suite scenario).
        plugin: ``package.module:factory`` of a controller outside fjmj (``--controller``);
            the file's ``[controller]`` table is then dropped (``--set controller.KEY=...``
            still sets the plug-in's gains).

    Raises:
        ScenarioError: any problem with the file, the overrides or a value (see `read_text`,
            `loads`).
        PluginError: `plugin` cannot be imported.
    """
    path = resolve(path)
    return loads(read_text(path), file=str(path), overrides=overrides, controller=controller,
                 plugin=plugin)


def resolve(path: str | Path) -> Path:
    """`path` itself when it exists or names a folder, else the shipped scenario of that name
    (`fjmj.data.find`), else `path` (which `read_text` then refuses).

    Raises:
        ScenarioError: a bare name (no folder in it) that is neither a file nor a shipped
            scenario.
    """
    from fjmj import data

    path = Path(path)
    if path.exists():
        return path
    found = data.find(str(path))
    if found is not None:
        return found
    if len(path.parts) == 1:
        raise ScenarioError(f"{shown(str(path))}: no such file, and no shipped scenario of "
                            "that name (`fjmj scenarios` lists them)")
    return path


def loads(text: str, *, file: str = "<scenario>", overrides: list[str] | tuple[str, ...] = (),
          controller: dict | None = None, plugin: str | None = None) -> Scenario:
    """`load_scenario` of a scenario's TOML text (`file` names it in errors).

    Raises:
        ScenarioError: text that is not TOML or is nested deeper than MAX_DEPTH, a bad
            override or a bad value.
        PluginError: `plugin` cannot be imported.
    """
    source, file = file, shown(file)
    data = parse_toml(text, file)
    spec = None
    if plugin is not None:  # the file's [controller] is dropped; `controller` sets its gains
        spec = (plugin, plugins.load_path(plugin))
        data["controller"] = dict(controller or {})
    elif controller is not None:
        data["controller"] = dict(controller)
    for assignment in overrides:
        apply_override(data, assignment, file=file)
    return parse_scenario(data, file=file, text=text, plugin=spec, overrides=tuple(overrides),
                          source=source,
                          controller_table=None if controller is None or plugin is not None
                          else dict(controller))
