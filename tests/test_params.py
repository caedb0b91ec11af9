"""RobotParams validation and the presets."""

import numpy as np
import pytest

from fjmj.params import (
    MASS_DISTRIBUTIONS,
    POINT_INERTIA_FRACTION,
    PRESETS,
    RobotParams,
    paper_2link,
    quanser_rotflex,
)


def base(**over):
    kw = dict(mass=[1.0, 1.0], length=[1.0, 1.0], stiffness=[100.0, 100.0],
              rotor_inertia=[1.0, 1.0], rotor_damping=[0.1, 0.1])
    kw.update(over)
    return RobotParams(**kw)


def test_paper_preset_matches_table_1():
    p = paper_2link()
    assert p.n == 2
    np.testing.assert_array_equal(p.mass, [1, 1])
    np.testing.assert_array_equal(p.length, [1, 1])
    np.testing.assert_array_equal(p.rotor_inertia, [1, 1])
    np.testing.assert_array_equal(p.rotor_damping, [0.1, 0.1])
    np.testing.assert_array_equal(p.stiffness, [100, 100])
    assert p.gravity == 9.8
    assert (p.mass_distribution, p.zero_angle, p.rotor_placement) == ("point", "down", "reduced")
    np.testing.assert_array_equal(p.com, p.length)
    np.testing.assert_array_equal(p.inertia, POINT_INERTIA_FRACTION * p.mass * p.length**2)


def test_rod_distribution():
    p = base(mass_distribution="rod")
    np.testing.assert_array_equal(p.com, [0.5, 0.5])
    np.testing.assert_allclose(p.inertia, [1 / 12, 1 / 12], rtol=0, atol=0)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("mass", [0.0, 1.0], "mass: every value must be > 0"),
        ("mass", [-1.0, 1.0], "mass: every value must be > 0"),
        ("length", [1.0, 0.0], "length: every value must be > 0"),
        ("length", [1.0, -2.0], "length: every value must be > 0"),
        ("stiffness", [0.0, 100.0], "stiffness: every value must be > 0"),
        ("stiffness", [-5.0, 100.0], "stiffness: every value must be > 0"),
        ("rotor_inertia", [1.0, 0.0], "rotor_inertia: every value must be > 0"),
        ("rotor_inertia", [-1.0, 1.0], "rotor_inertia: every value must be > 0"),
        ("rotor_damping", [-0.1, 0.1], "rotor_damping: every value must be >= 0"),
        ("stiffness", [100.0, 100.0, 100.0], "stiffness: expected 2 values (one per joint), got 3"),
        ("rotor_inertia", [1.0], "rotor_inertia: expected 2 values (one per joint), got 1"),
        ("length", [1.0, np.nan], "length: every value must be finite"),
        ("zero_angle", "up", "zero_angle: expected one of"),
        ("rotor_placement", "floating", "rotor_placement: expected one of"),
        ("mass_distribution", "cloud", "mass_distribution: expected one of"),
        ("gravity", -9.8, "gravity: expected a finite value >= 0"),
        ("rotor_frictionloss", [-0.1, 0.0], "rotor_frictionloss: every value must be >= 0"),
        ("rotor_frictionloss", [0.1, np.inf], "rotor_frictionloss: every value must be finite"),
        ("stiffness_cubic", [0.0, -1.0], "stiffness_cubic: every value must be >= 0"),
        ("stiffness_cubic", [1.0], "stiffness_cubic: expected 2 values (one per joint), got 1"),
    ],
)
def test_bad_parameters_are_rejected_naming_the_field(field, value, message):
    with pytest.raises(ValueError, match="^" + message.replace("(", r"\(").replace(")", r"\)")):
        base(**{field: value})


def test_n_out_of_range():
    with pytest.raises(ValueError,
                       match=r"^mass: expected 1 to 10 values \(one per link\), got 11$"):
        RobotParams(mass=np.ones(11), length=np.ones(11), stiffness=np.ones(11),
                    rotor_inertia=np.ones(11), rotor_damping=np.ones(11))


def test_general_requires_com_and_inertia():
    with pytest.raises(ValueError, match="com, inertia: both are required"):
        base(mass_distribution="general", com=[0.5, 0.5])
    with pytest.raises(ValueError, match="given only with mass_distribution='general'"):
        base(com=[0.5, 0.5], inertia=[0.1, 0.1])
    p = base(mass_distribution="general", com=[0.3, 0.4], inertia=[0.1, 0.2])
    np.testing.assert_array_equal(p.com, [0.3, 0.4])


def test_arrays_are_read_only_and_params_frozen():
    p = paper_2link()
    with pytest.raises(ValueError):
        p.mass[0] = 2.0
    with pytest.raises(AttributeError):
        p.gravity = 1.0  # type: ignore[misc]


def test_replace_keeps_other_fields():
    p = paper_2link().replace(rotor_damping=[0.0, 0.0], zero_angle="horizontal")
    np.testing.assert_array_equal(p.rotor_damping, [0, 0])
    assert p.zero_angle == "horizontal"
    np.testing.assert_array_equal(p.stiffness, [100, 100])


def test_nonidealities_default_to_zero_and_survive_replace_and_dicts():
    p = paper_2link()
    np.testing.assert_array_equal(p.rotor_frictionloss, [0, 0])
    np.testing.assert_array_equal(p.stiffness_cubic, [0, 0])
    q = p.replace(rotor_frictionloss=[0.2, 0.3], stiffness_cubic=[1000.0, 0.0])
    r = q.replace(zero_angle="horizontal")
    np.testing.assert_array_equal(r.rotor_frictionloss, [0.2, 0.3])
    np.testing.assert_array_equal(r.stiffness_cubic, [1000, 0])
    back = RobotParams.from_dict(q.to_dict())
    assert back.to_dict() == q.to_dict()
    assert q.to_dict()["stiffness_cubic"] == [1000.0, 0.0]
    # A dict recorded before these fields existed still loads, with zeros.
    old = {k: v for k, v in p.to_dict().items()
           if k not in ("rotor_frictionloss", "stiffness_cubic")}
    np.testing.assert_array_equal(RobotParams.from_dict(old).stiffness_cubic, [0, 0])


def test_quanser_rotflex_preset():
    p = quanser_rotflex()
    assert PRESETS["quanser_rotflex"] is quanser_rotflex
    assert p.n == 1 and p.gravity == 0.0
    assert (p.mass_distribution, p.zero_angle, p.rotor_placement) == (
        "general", "horizontal", "reduced")
    np.testing.assert_array_equal(p.stiffness, [1.61])
    np.testing.assert_array_equal(p.rotor_inertia, [0.0021])
    np.testing.assert_array_equal(p.rotor_damping, [0.004])
    # The link's inertia about the joint, m c² + I_c, is the quoted 0.0059 kg·m² for every
    # distribution (to one rounding; "point" adds its 1e-12 relative COM inertia).
    for dist in MASS_DISTRIBUTIONS:
        q = quanser_rotflex(mass_distribution=dist)
        about_joint = float(q.mass[0] * q.com[0] ** 2 + q.inertia[0])
        assert abs(about_joint - 0.0059) <= 0.0059 * (2 * np.finfo(float).eps
                                                      + POINT_INERTIA_FRACTION)
    np.testing.assert_array_equal(p.mass, [0.065])
    np.testing.assert_array_equal(p.com, [0.15])
    assert abs(p.inertia[0] - 0.0044375) <= 1e-18
