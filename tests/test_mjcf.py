"""MJCF builder: committed files are reproducible, names are stable, every model steps cleanly."""


import mujoco
import numpy as np
import pytest

from fjmj import crosscheck as cc
from fjmj import data, mjcf
from fjmj.params import PRESETS, paper_2link
from fjmj.plant import MujocoPlant

MODELS = data.MODELS


@pytest.mark.parametrize("name", sorted(mjcf.committed_models()))
def test_regenerated_mjcf_equals_committed_file(name):
    assert (MODELS / name).read_text() == mjcf.committed_models()[name]


@pytest.mark.parametrize("name", sorted(mjcf.committed_models()))
def test_committed_models_compile_and_step_2s_without_warning(name):
    m = mujoco.MjModel.from_xml_path(str(MODELS / name))
    d = mujoco.MjData(m)
    d.ctrl[:] = 1.0
    mujoco.mj_step(m, d, 2000)
    assert [int(w.number) for w in d.warning] == [0] * len(d.warning)
    assert np.all(np.isfinite(d.qpos))
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert m.opt.timestep == 1e-3


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_presets_compile_and_step_without_warning(preset):
    assert cc.check_warnings(PRESETS[preset](), preset).passed


def test_nonidealities_step_without_warning_and_leave_ideal_mjcf_alone():
    p = paper_2link().replace(rotor_frictionloss=[0.3, 0.3], stiffness_cubic=[1000.0, 1000.0])
    assert cc.check_warnings(p, "nonideal").passed
    xml = mjcf.to_xml_string(p)
    assert xml.count('frictionloss="0.29999999999999999"') == 2
    assert xml.count('stiffness="100 0 1000"') == 2
    # With both zero, the MJCF is the ideal arm's, byte for byte.
    zero = paper_2link().replace(rotor_frictionloss=[0.0, 0.0], stiffness_cubic=[0.0, 0.0])
    assert mjcf.to_xml_string(zero) == mjcf.to_xml_string(paper_2link())


@pytest.mark.parametrize("n", range(1, 11))
def test_random_models_step_without_warning(n):
    p = cc.random_params(np.random.default_rng(n), n)
    assert cc.check_warnings(p, f"n={n}").passed


def test_names_and_structure():
    p = paper_2link()
    m = MujocoPlant(p).model
    for i in range(2):
        for kind, name in [(mujoco.mjtObj.mjOBJ_BODY, f"link_{i}"),
                           (mujoco.mjtObj.mjOBJ_BODY, f"rotor_{i}"),
                           (mujoco.mjtObj.mjOBJ_JOINT, f"link_joint_{i}"),
                           (mujoco.mjtObj.mjOBJ_JOINT, f"rotor_joint_{i}"),
                           (mujoco.mjtObj.mjOBJ_TENDON, f"spring_{i}"),
                           (mujoco.mjtObj.mjOBJ_ACTUATOR, f"motor_{i}"),
                           (mujoco.mjtObj.mjOBJ_SITE, f"tip_{i}")]:
            assert mujoco.mj_name2id(m, kind, name) >= 0, name
        t = m.tendon(f"spring_{i}")
        assert m.tendon_stiffness[t.id] == 100.0
        np.testing.assert_array_equal(m.tendon_lengthspring[t.id], [0.0, 0.0])
        rj = m.joint(f"rotor_joint_{i}")
        # armature + body inertia about the axis is J = 1 to one rounding.
        total = m.dof_armature[rj.dofadr[0]] + m.body_inertia[m.body(f"rotor_{i}").id][1]
        assert abs(total - 1.0) <= 2.3e-16
        assert m.dof_damping[rj.dofadr[0]] == 0.1
        a = m.actuator(f"motor_{i}")
        assert a.gear[0] == 1.0 and m.actuator_trnid[a.id][0] == rj.id
    assert m.body_parentid[m.body("rotor_1").id] == 0  # reduced: branch off the world


def test_mounted_rotor_rides_on_previous_link():
    m = MujocoPlant(paper_2link(rotor_placement="mounted")).model
    assert m.body_parentid[m.body("rotor_1").id] == m.body("link_0").id
    assert m.body_parentid[m.body("rotor_0").id] == 0
    assert m.body_mass[m.body("rotor_1").id] == 0.5


def test_ctrl_limit_and_bad_arguments():
    p = paper_2link()
    m = MujocoPlant(p, ctrl_limit=np.array([3.0, 4.0])).model
    np.testing.assert_array_equal(m.actuator_ctrlrange, [[-3, 3], [-4, 4]])
    with pytest.raises(ValueError, match="integrator: expected one of"):
        mjcf.build_mjcf(p, integrator="Verlet")
    with pytest.raises(ValueError, match="timestep: expected a finite value > 0"):
        mjcf.build_mjcf(p, timestep=0.0)
    with pytest.raises(ValueError, match=r"ctrl_limit\[1\]"):
        mjcf.build_mjcf(p, ctrl_limit=np.array([1.0, -1.0]))


def test_sensors_report_the_state_in_paper_order():
    plant = MujocoPlant(paper_2link())
    x = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8])
    plant.reset(x)
    np.testing.assert_array_equal(plant.measured_state(), x)
    np.testing.assert_array_equal(plant.state(), x)


def _reference_xml(params, **kwargs) -> str:
    """The dm_control element tree's text: what `mjcf.to_xml_string` must equal."""
    return mjcf.build_mjcf(params, **kwargs).to_xml_string(precision=17)


def _random_arm(rng: np.random.Generator, n: int):
    """An arm with every optional feature drawn: mass distribution, placement, zero angle,
    rotor friction and cubic springs on some joints, rotor masses, and magnitudes over many
    decades (so that every kind of %.17g text appears: integers, long fractions, exponents)."""
    from fjmj.params import MASS_DISTRIBUTIONS, ZERO_ANGLES, RobotParams

    dist = MASS_DISTRIBUTIONS[int(rng.integers(len(MASS_DISTRIBUTIONS)))]
    mass = rng.uniform(0.2, 3.0, n) * 10.0 ** rng.integers(-4, 5)
    length = rng.uniform(0.05, 2.0, n)
    if rng.random() < 0.2:  # short decimals and whole numbers
        mass, length = np.round(mass, 1) + 1.0, np.round(length, 1) + 0.1
    extra = {}
    if dist == "general":
        extra = {"com": rng.uniform(0.0, 1.0, n) * length,
                 "inertia": rng.uniform(0.01, 0.3, n) * mass * length**2}
    for key, scale in (("rotor_frictionloss", 1.0), ("stiffness_cubic", 1e4)):
        if rng.random() < 0.4:
            extra[key] = np.where(rng.random(n) < 0.5, 0.0, rng.uniform(0, scale, n))
    if rng.random() < 0.4:
        extra["rotor_mass"] = rng.uniform(1e-3, 2.0, n)
    if rng.random() < 0.5:
        extra["link_damping"] = rng.uniform(0.0, 0.3, n)
    return RobotParams(
        mass=mass, length=length,
        stiffness=rng.uniform(1.0, 300.0, n) * 10.0 ** rng.integers(-2, 6),
        rotor_inertia=rng.uniform(0.05, 2.0, n) * 10.0 ** rng.integers(-7, 3),
        rotor_damping=np.zeros(n) if rng.random() < 0.2 else rng.uniform(0.0, 0.5, n),
        mass_distribution=dist,
        gravity=float(rng.choice([9.81, 9.8, 0.0, 1.62, 1e-300, 123456.789])),
        zero_angle=ZERO_ANGLES[int(rng.integers(2))],
        rotor_placement=("reduced", "mounted")[int(rng.integers(2))], **extra)


@pytest.mark.parametrize("n", range(1, 10))
def test_text_builder_equals_the_dm_control_tree_byte_for_byte(n):
    """60 random arms of n links, each with random plant settings (timestep, integrator,
    torque limits, model name): the direct text is the dm_control tree's, to the byte."""
    rng = np.random.default_rng(1000 + n)
    for case in range(60):
        p = _random_arm(rng, n)
        kwargs = {}
        if rng.random() < 0.5:
            kwargs["timestep"] = float(rng.choice([1e-3, 5e-4, 2e-3, 1e-4, 0.1, 1e-9, 3.3e-4]))
        if rng.random() < 0.5:
            kwargs["integrator"] = mjcf.INTEGRATORS[int(rng.integers(len(mjcf.INTEGRATORS)))]
        if rng.random() < 0.4:
            kwargs["ctrl_limit"] = rng.uniform(0.01, 100.0, n) * 10.0 ** rng.integers(-3, 4)
        if rng.random() < 0.3:
            kwargs["model_name"] = f"arm.{case}-x_{n}"
        assert mjcf.to_xml_string(p, **kwargs) == _reference_xml(p, **kwargs), (case, kwargs)


def test_text_builder_matches_every_preset_and_odd_model_names():
    """Every preset in both placements, and model names that XML escapes (these go through
    dm_control itself), give the tree's text."""
    for name, preset in sorted(PRESETS.items()):
        for placement in ("reduced", "mounted"):
            p = preset(rotor_placement=placement)
            assert mjcf.to_xml_string(p) == _reference_xml(p), (name, placement)
    p = paper_2link()
    for model_name in ('a&b', 'q"uote', "<x>", "tab\there", "ünï", "", None, "paper_2link"):
        assert (mjcf.to_xml_string(p, model_name=model_name)
                == _reference_xml(p, model_name=model_name)), model_name


@pytest.mark.parametrize("kwargs", [
    {"integrator": "Verlet"}, {"integrator": "rk4"}, {"timestep": 0.0}, {"timestep": -1e-3},
    {"timestep": float("nan")}, {"timestep": float("inf")},
    {"ctrl_limit": np.array([1.0, -1.0])}, {"ctrl_limit": np.array([np.nan, 1.0])},
    {"ctrl_limit": np.array([1.0, np.inf])}, {"ctrl_limit": np.array([0.0, 1.0])},
    {"ctrl_limit": np.array([1.0])},
])
def test_text_builder_raises_what_the_tree_raises(kwargs):
    p = paper_2link()
    with pytest.raises(Exception) as ref:
        _reference_xml(p, **kwargs)
    with pytest.raises(type(ref.value)) as new:
        mjcf.to_xml_string(p, **kwargs)
    assert str(new.value) == str(ref.value)
