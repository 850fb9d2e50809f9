"""Domain randomisation (issue 15): the ``randomize`` scene keyword.

``randomize`` maps some of a scene's physical values to ``[low, high]`` ranges; at
every reset each is drawn uniformly from its range by the env's own generator
(``env.np_random``, so a seed repeats the draws; in a native vector env each copy
draws from its own, as a copy of ``SyncVectorEnv`` does), in the fixed order of
:data:`RANDOMIZE_KEYS`, before the task's start is drawn. The drawn values are in
the reset's and every step's ``info`` under their keyword names. What may be drawn:

* ``young_modulus`` [Pa], ``poisson_ratio``, ``density`` [kg/m³]: the body's material
  (:func:`gradelastic_env.sim.materials.model_parameters`);
* ``table_friction`` (2D scenes: the table's ``μ g`` [m/s²]) or ``floor_friction``
  (3D scenes: the table's Coulomb μ), and ``manipulator_friction``;
* ``manipulator_radius`` [m].

Each bound is checked as the keyword itself is; a range whose stiffest corner needs
more than ``max_substeps`` sub-steps per env step is refused when the env is made,
not at some later reset.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..sim import checks
from ..sim.checks import ParameterError
from ..sim.materials import POISSON_RATIO_MAX

__all__ = ["RANDOMIZE_KEYS", "MATERIAL_KEYS", "check_ranges", "draw", "corners"]

# Everything that may be drawn, in the order it is drawn.
RANDOMIZE_KEYS = ("young_modulus", "poisson_ratio", "density", "table_friction",
                  "floor_friction", "manipulator_friction", "manipulator_radius")
# The ones that set the body's material (and the 3D body's rest on the table).
MATERIAL_KEYS = ("young_modulus", "poisson_ratio", "density")

_BOUNDS = {
    "young_modulus": ("positive finite numbers", checks.positive),
    "poisson_ratio": (f"numbers in [0, {POISSON_RATIO_MAX:g}]",
                      lambda n, v: checks.in_range(n, v, 0.0, POISSON_RATIO_MAX)),
    "density": ("positive finite numbers", checks.positive),
    "table_friction": ("finite numbers >= 0", checks.non_negative),
    "floor_friction": ("finite numbers >= 0", checks.non_negative),
    "manipulator_friction": ("finite numbers >= 0", checks.non_negative),
    "manipulator_radius": ("positive finite numbers", checks.positive),
}


def check_ranges(value, allowed: tuple[str, ...]) -> dict[str, tuple[float, float]]:
    """``randomize`` as ``{key: (low, high)}`` in draw order; ``allowed`` the keys this
    scene has. ``None`` or ``{}``: nothing is drawn."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ParameterError("randomize", f"a mapping of {', '.join(allowed)} to [low, high] "
                             "ranges, or null", value)
    unknown = [k for k in value if k not in allowed]
    if unknown:
        raise ParameterError("randomize", f"a mapping of {', '.join(allowed)} to [low, high] "
                             f"ranges (unknown key {unknown[0]!r})", dict(value))
    ranges = {}
    for key in (k for k in RANDOMIZE_KEYS if k in value):
        name = f"randomize[{key!r}]"
        what, check = _BOUNDS[key]
        pair = value[key]
        allowed_text = f"a range [low, high] of {what} with low <= high"
        if isinstance(pair, (str, bytes, Mapping)) or not hasattr(pair, "__len__") or len(pair) != 2:
            raise ParameterError(name, allowed_text, pair)
        try:
            low, high = (check(name, bound) for bound in pair)
        except ParameterError:
            raise ParameterError(name, allowed_text, pair) from None
        if low > high:
            raise ParameterError(name, allowed_text, pair)
        ranges[key] = (low, high)
    return ranges


def draw(ranges: dict[str, tuple[float, float]], rng: np.random.Generator) -> dict[str, float]:
    """One value per range, uniform in ``[low, high]``, in the ranges' (draw) order."""
    return {key: float(rng.uniform(low, high)) for key, (low, high) in ranges.items()}


def corners(ranges: dict[str, tuple[float, float]], keys: tuple[str, ...]):
    """Every combination of the low and high ends of the ranges of ``keys`` (those
    present): the candidates for the stiffest draw."""
    present = [k for k in keys if k in ranges]
    for bits in range(1 << len(present)):
        yield {k: ranges[k][(bits >> i) & 1] for i, k in enumerate(present)}
