"""``[sensors]``: <quantity>_noise (standard deviation) and <quantity>_resolution
(quantization step) for each block of the measured state (q, dq, theta, dtheta)."""

from __future__ import annotations

import numpy as np

from fjmj import sensors
from fjmj.errors import brief
from fjmj.scenario.toml import Table


def parse(table: Table, n: int, seed: int) -> sensors.SensorModel:
    """The sensor model of an n-joint robot, its noise drawn from `seed` (run.seed).

    Raises:
        ScenarioError: an unknown key, a negative value or a list of the wrong length.
    """
    noise = np.zeros((4, n))
    resolution = np.zeros((4, n))
    for j, (name, unit) in enumerate(zip(sensors.QUANTITIES, sensors.UNITS, strict=True)):
        for key, out in ((f"{name}_noise", noise), (f"{name}_resolution", resolution)):
            value = table.numbers(key)
            if value is None:
                continue
            if value.ndim > 1 or (value.ndim == 1 and value.shape[0] != n):
                raise table.error(key, f"a number or a list of {n} numbers ({unit})")
            if np.any(value < 0):
                raise table.error(key, f"numbers >= 0 ({unit}), got {brief(value.tolist())}")
            out[j] = value
    table.finish()
    return sensors.SensorModel(n=n, noise=noise, resolution=resolution, seed=seed)
