"""Scene settings: defaults from ``scenes/<name>.yaml`` (package data beside this
module, read with :mod:`importlib.resources`, so any install has them), keyword overrides,
validation, and the choice of mesh under an element budget.

Every scene parameter is a keyword of ``gymnasium.make``; unknown keywords and bad
values raise ``ValueError`` naming the keyword and what is allowed. YAML values are
plain data (``yaml.safe_load``); nothing is evaluated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..sim.mesh import Mesh, build_mesh
from ..sim.voxels import SHAPES, VoxelError, load_voxels, make_shape

__all__ = [
    "SCENE_PACKAGE",
    "scene_names",
    "SceneError",
    "load_scene_defaults",
    "resolve_scene",
    "choose_mesh",
    "MeshChoice",
]

# The scene YAML files ship inside the package (package data), next to the envs.
SCENE_PACKAGE = "gradelastic_env.envs.scenes"


class SceneError(ValueError):
    """A scene keyword is unknown or has a value outside what is allowed."""


def _is_number(value) -> bool:
    numeric = isinstance(value, (int, float, np.integer, np.floating))
    return numeric and not isinstance(value, bool) and math.isfinite(value)


def _positive(name, value):
    if not _is_number(value) or value <= 0:
        raise SceneError(f"{name} must be a positive finite number, got {value!r}")
    return float(value)


def _non_negative(name, value):
    if not _is_number(value) or value < 0:
        raise SceneError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


def _fraction(name, value):
    value = _non_negative(name, value)
    if value >= 1:
        raise SceneError(f"{name} must be in [0, 1), got {value!r}")
    return value


def _int_at_least(minimum, allow_none=False):
    def check(name, value):
        if allow_none and value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
            extra = " or null" if allow_none else ""
            raise SceneError(f"{name} must be an integer >= {minimum}{extra}, got {value!r}")
        return int(value)

    return check


def _shape(name, value):
    allowed = f"one of {', '.join(sorted(SHAPES))} or a .png/.npy path"
    if not isinstance(value, str) or not value:
        raise SceneError(f"{name} must be {allowed}, got {value!r}")
    if value in SHAPES or Path(value).suffix.lower() in (".png", ".npy"):
        return value
    raise SceneError(f"{name} must be {allowed}, got {value!r}")


def _names(name, value):
    """A non-empty list of strings (the kinds are checked by the task that reads them)."""
    if isinstance(value, str) or not isinstance(value, (list, tuple)) or not value or not all(
        isinstance(v, str) and v for v in value
    ):
        raise SceneError(f"{name} must be a non-empty list of names, got {value!r}")
    return tuple(value)


# keyword -> validator; the YAML of a scene must give every one of them.
VALIDATORS = {
    "shape": _shape,
    "size": _int_at_least(2),
    "body_diameter": _positive,
    "stiffness": _positive,
    "density": _positive,
    "damping": _non_negative,
    "poisson": _fraction,
    "table_friction": _non_negative,
    "control_dt": _positive,
    "manipulator_radius": _positive,
    "manipulator_speed": _positive,
    "manipulator_friction": _non_negative,
    "grade": _int_at_least(0),
    "max_level": _int_at_least(0, allow_none=True),
    "element_budget": _int_at_least(1, allow_none=True),
    "arena_half_size": _positive,
    "goal_tolerance": _positive,
    "plastic_yield": _non_negative,
    "plastic_creep": _non_negative,
    "plastic_cap": _non_negative,
    "success_threshold": _positive,
    "targets": _names,
    "render_width": _int_at_least(16),
    "render_height": _int_at_least(16),
}


def scene_names() -> list[str]:
    """The scenes shipped with the package (``scenes/*.yaml``)."""
    folder = resources.files(SCENE_PACKAGE)
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))


def load_scene_defaults(scene: str) -> dict[str, Any]:
    """The defaults of the packaged ``scenes/<scene>.yaml``."""
    resource = resources.files(SCENE_PACKAGE).joinpath(f"{scene}.yaml")
    try:
        text = resource.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SceneError(
            f"no scene file {scene}.yaml in {SCENE_PACKAGE} (scenes: {', '.join(scene_names()) or 'none'})"
        ) from None
    data = yaml.safe_load(text)
    if not isinstance(data, dict):
        raise SceneError(f"scene file {scene}.yaml must hold a mapping of keywords")
    return data


def resolve_scene(scene: str, allowed: tuple[str, ...], overrides: dict[str, Any]) -> dict[str, Any]:
    """Merge a scene's YAML defaults with keyword overrides and validate them all.

    ``allowed`` names the keywords this scene accepts (a subset of ``VALIDATORS``).
    """
    defaults = load_scene_defaults(scene)
    for source, keys in (("scene file", defaults), ("keyword", overrides)):
        unknown = sorted(set(keys) - set(allowed))
        if unknown:
            raise SceneError(
                f"unknown {source} argument(s) {', '.join(map(repr, unknown))} for scene {scene!r}; "
                f"allowed: {', '.join(allowed)}"
            )
    missing = sorted(set(allowed) - set(defaults))
    if missing:
        raise SceneError(f"scene file for {scene!r} lacks {', '.join(missing)}")
    merged = {**defaults, **overrides}
    return {key: VALIDATORS[key](key, merged[key]) for key in allowed}


@dataclass(frozen=True)
class MeshChoice:
    """The mesh a scene runs on and how it was chosen."""

    mesh: Mesh
    size: int | None
    grade: int
    max_level: int | None
    budget: int | None

    def describe(self) -> str:
        level = "none" if self.max_level is None else self.max_level
        size = "file" if self.size is None else self.size
        return (f"size={size}, grade={self.grade}, max_level={level}, "
                f"elements={self.mesh.n_elements}, budget={self.budget}")


# Candidate settings under a budget, most accurate last for each resolution:
# grades 0..3, then the full-resolution reference (max_level 0).
_BUDGET_GRADES = ((0, None), (1, None), (2, None), (3, None), (0, 0))
_BUDGET_SIZES = (8, 10, 12, 14, 16, 20, 24, 28, 32, 40, 48, 56, 64, 80, 96, 112, 128)


def _voxels_of(shape: str, size: int | None, dim: int) -> np.ndarray:
    try:
        if shape in SHAPES:
            return make_shape(shape, dim, size)
        return load_voxels(shape)
    except VoxelError as exc:
        raise SceneError(f"shape: {exc}") from None


def choose_mesh(
    shape: str,
    size: int,
    grade: int,
    max_level: int | None,
    element_budget: int | None,
    dim: int = 2,
    **mesh_kwargs,
) -> MeshChoice:
    """Build the scene's mesh.

    Without a budget: ``shape`` at ``size`` with ``grade`` and ``max_level``. With
    ``element_budget = N``: the most accurate mesh with at most ``N`` elements —
    the highest resolution (voxels across) first, then the highest grade, the
    full-resolution reference counting as the most accurate at its resolution.
    Primitive shapes try resolutions up to 128 voxels; a file keeps its own
    resolution and only the grade is chosen. The body's world size is the
    caller's (``voxel_size`` in ``mesh_kwargs`` is set per resolution by
    ``body_diameter``).
    """
    diameter = mesh_kwargs.pop("body_diameter")
    if element_budget is None:
        grid = _voxels_of(shape, size, dim)
        mesh = build_mesh(grid, grade=grade, max_level=max_level,
                          voxel_size=diameter / max(grid.shape), **mesh_kwargs)
        return MeshChoice(mesh, size if shape in SHAPES else None, grade, max_level, None)
    sizes = _BUDGET_SIZES if shape in SHAPES else (None,)
    best = None
    smallest = None
    for s in sizes:
        grid = _voxels_of(shape, s, dim)
        fitted_here = False
        for g, m in _BUDGET_GRADES:
            mesh = build_mesh(grid, grade=g, max_level=m,
                              voxel_size=diameter / max(grid.shape), **mesh_kwargs)
            if smallest is None or mesh.n_elements < smallest:
                smallest = mesh.n_elements
            if mesh.n_elements <= element_budget:
                best = MeshChoice(mesh, s, g, m, element_budget)
                fitted_here = True
        if not fitted_here and best is not None:
            break  # finer resolutions only cost more
    if best is None:
        raise SceneError(
            f"element_budget={element_budget} is below the smallest mesh of shape {shape!r} "
            f"({smallest} elements); allowed: an integer >= {smallest} or null"
        )
    return best
