"""Scene settings: defaults from ``scenes/<name>.yaml`` (package data beside this
module, read with :mod:`importlib.resources`, so any install has them), keyword overrides,
validation, and the choice of mesh under an element budget.

Every scene parameter is a keyword of ``gymnasium.make``; an unknown keyword raises
``TypeError`` (Python's wording), a bad value ``ValueError`` naming the keyword and
what is allowed. Each keyword is checked once, by its owner: this module checks the
scene's own (``SCENE_CHECKS``), the mesh and the world's settings check the rest. YAML values are
plain data (``yaml.safe_load``); nothing is evaluated.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..sim import checks
from ..sim.checks import ParameterError
from ..sim.materials import material_moduli, model_parameters
from ..sim.mesh import Mesh, build_mesh
from ..sim.voxels import SHAPES, VoxelError, load_voxels, make_shape

__all__ = [
    "SCENE_PACKAGE",
    "SceneMaterial",
    "scene_material",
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
    """A scene file is missing or malformed, or a scene keyword's value is outside
    what is allowed."""


def _shape(name, value):
    allowed = f"one of {', '.join(sorted(SHAPES))} or a .png/.npy path"
    if isinstance(value, str) and value and (
            value in SHAPES or Path(value).suffix.lower() in (".png", ".npy")):
        return value
    raise ParameterError(name, allowed, value)


def _names(name, value):
    """A non-empty list of strings (the kinds are checked by the task that reads them)."""
    if isinstance(value, str) or not isinstance(value, (list, tuple)) or not value or not all(
        isinstance(v, str) and v for v in value
    ):
        raise ParameterError(name, "a non-empty list of names", value)
    return tuple(value)


def _at_least(minimum, allow_none=False):
    return lambda name, value: checks.integer(name, value, minimum, allow_none, none="null")


def _iou(name, value):
    return checks.in_range(name, value, 0.0, 1.0, low_open=True)


# The keywords the scene layer owns: keyword -> check. Every other keyword of a
# scene goes down to the simulator under the same name (or is renamed by the env,
# e.g. manipulator_radius -> Manipulator.radius), which checks it once, there.
SCENE_CHECKS = {
    "shape": _shape,
    "size": _at_least(2),
    "body_diameter": checks.positive,
    "manipulator_speed": checks.positive,  # the env scales velocities by it: > 0
    "element_budget": _at_least(1, allow_none=True),
    "arena_half_size": checks.positive,
    "goal_tolerance": checks.positive,
    "success_threshold": _iou,
    "targets": _names,
    "render_width": _at_least(16),
    "render_height": _at_least(16),
}


@dataclass(frozen=True)
class SceneMaterial:
    """A scene's body material: ``young_modulus`` [Pa], ``poisson_ratio`` (2D: plane
    strain), ``density`` [kg/m³, 2D per metre of thickness], and the model's own values
    they map to (:func:`gradelastic_env.sim.materials.model_parameters`): the mesh's
    ``stiffness`` and the world's ``volume_stiffness``. ``raw``: the scene gave the
    model's values itself (``stiffness`` / ``volume_stiffness`` keywords), and the SI
    values are what they amount to (:func:`~gradelastic_env.sim.materials.material_moduli`)."""

    young_modulus: float
    poisson_ratio: float
    density: float
    stiffness: float
    volume_stiffness: float
    raw: bool = False

    def drawn(self, dim: int, young_modulus: float | None = None,
              poisson_ratio: float | None = None, density: float | None = None
              ) -> SceneMaterial:
        """This material with some SI values replaced (``None`` keeps one); a raw
        material takes only another density."""
        density = self.density if density is None else density
        if self.raw:
            return SceneMaterial(self.young_modulus, self.poisson_ratio, density,
                                 self.stiffness, self.volume_stiffness, True)
        E = self.young_modulus if young_modulus is None else young_modulus
        nu = self.poisson_ratio if poisson_ratio is None else poisson_ratio
        return SceneMaterial(E, nu, density, *model_parameters(E, nu, dim))


def scene_material(cfg: dict[str, Any], explicit, dim: int) -> SceneMaterial:
    """The body's material of a resolved scene (``cfg``; ``explicit``: the keywords the
    caller passed). ``young_modulus`` and ``poisson_ratio`` map onto the model; the
    expert keywords ``stiffness`` and ``volume_stiffness`` (``null`` by default: the
    model's own values, in Pa and relative to the shape stiffness) replace what they
    map to, and may not be passed together with them."""
    raw = [k for k in ("stiffness", "volume_stiffness") if cfg[k] is not None]
    si = [k for k in ("young_modulus", "poisson_ratio") if k in explicit]
    if raw and si:
        raise ValueError(
            f"{si[0]} and {raw[0]} were both given: stiffness and volume_stiffness are the "
            "model's own values, which young_modulus and poisson_ratio map to "
            "(gradelastic_env.sim.materials.model_parameters); pass one pair or the other")
    E, nu = cfg["young_modulus"], cfg["poisson_ratio"]
    stiffness, volume_stiffness = model_parameters(E, nu, dim)  # checks E and nu
    if not raw:
        return SceneMaterial(float(E), float(nu), cfg["density"], stiffness, volume_stiffness)
    if cfg["stiffness"] is not None:
        stiffness = checks.positive("stiffness", cfg["stiffness"])
    if cfg["volume_stiffness"] is not None:
        volume_stiffness = checks.non_negative("volume_stiffness", cfg["volume_stiffness"])
    E, nu = material_moduli(stiffness, volume_stiffness, dim)
    return SceneMaterial(E, nu, cfg["density"], stiffness, volume_stiffness, True)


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


def resolve_scene(scene: str, allowed: tuple[str, ...], overrides: dict[str, Any],
                  caller: str = "__init__()") -> dict[str, Any]:
    """Merge a scene's YAML defaults with keyword overrides; check the keywords the
    scene layer owns (``SCENE_CHECKS``).

    ``allowed`` names the keywords this scene accepts. An unknown keyword raises
    ``TypeError`` in Python's own words (``caller`` is the function the user
    called, e.g. ``PushEnv.__init__()``), then the allowed keywords: frameworks
    that probe an env with extra keywords fall back on exactly that. A scene file
    that lacks a keyword or holds an unknown one raises :class:`SceneError`.
    """
    unknown = [key for key in overrides if key not in allowed]
    if unknown:
        raise TypeError(f"{caller} got an unexpected keyword argument {unknown[0]!r}; "
                        f"allowed: {', '.join(allowed)}")
    defaults = load_scene_defaults(scene)
    unknown = sorted(set(defaults) - set(allowed))
    if unknown:
        raise SceneError(f"scene file {scene}.yaml holds unknown keyword(s) "
                         f"{', '.join(map(repr, unknown))}; allowed: {', '.join(allowed)}")
    missing = sorted(set(allowed) - set(defaults))
    if missing:
        raise SceneError(f"scene file {scene}.yaml lacks {', '.join(missing)}")
    merged = {**defaults, **overrides}
    return {key: SCENE_CHECKS[key](key, merged[key]) if key in SCENE_CHECKS else merged[key]
            for key in allowed}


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
