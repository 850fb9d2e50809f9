"""Optional dependencies: import one, or fail with the ``pip install`` line that
brings it.

The core install (numpy, numba, scipy, gymnasium, pyyaml, pillow) makes and steps
every environment. The rest are extras of the package (``pyproject.toml``):
``train`` (agents), ``plot`` (figures), ``viewer`` (the window), ``fidelity``
(the finite-element reference of ``gradelastic bench fidelity``), ``distributed``
(Ray RLlib, in an environment of its own: it pins an older gymnasium). This module is a
leaf: it imports nothing of the package, so any layer may use it.
"""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["EXTRAS", "MissingExtra", "require"]

# module -> the extra that installs it
EXTRAS = {
    "stable_baselines3": "train",
    "torch": "train",
    "tensorboard": "train",
    "tqdm": "train",
    "rich": "train",
    "moviepy": "train",
    "matplotlib": "plot",
    "skfem": "fidelity",
    "pygame": "viewer",
    "ray": "distributed",
}


class MissingExtra(ImportError):
    """An optional dependency is not installed; the message names the extra."""


def require(module: str, purpose: str) -> ModuleType:
    """Import ``module`` (e.g. ``"matplotlib.pyplot"``) or raise :class:`MissingExtra`
    saying that ``purpose`` needs it and which ``pip install`` line gives it."""
    top = module.split(".", 1)[0]
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        if exc.name is not None and exc.name.split(".", 1)[0] != top:
            raise  # the module is there but one of its own imports failed: not ours to rename
        extra = EXTRAS.get(top)
        hint = (f"pip install 'gradelastic_env[{extra}]'" if extra is not None
                else f"pip install {top}")
        raise MissingExtra(f"{purpose} needs {top}, which is not installed: {hint}",
                           name=top) from exc
