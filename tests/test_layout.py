"""The package's architecture holds: one way down (sim -> envs -> bench -> cli), the
simulator never imports gymnasium, the environments never call a kernel, and every
kernel that calls another module's kernels is keyed on their sources in numba's cache."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "gradelastic_env"
# a layer may import its own and the layers before it (extras.py is a leaf any may use)
LAYERS = ("sim", "envs", "bench", "cli")


def _layer(module: Path) -> str | None:
    rel = module.relative_to(PACKAGE)
    if rel.parts[0] in ("sim", "envs", "bench"):
        return rel.parts[0]
    if rel.name == "cli.py":
        return "cli"
    return None


def _imports(module: Path) -> list[str]:
    """Absolute names of the package modules ``module`` imports (relative resolved)."""
    tree = ast.parse(module.read_text())
    parts = ("gradelastic_env",) + module.relative_to(PACKAGE).with_suffix("").parts
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = parts[: len(parts) - node.level]
                name = ".".join(base + ((node.module,) if node.module else ()))
            else:
                name = node.module or ""
            names.append(name)
            names += [f"{name}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names += [a.name for a in node.names]
    return names


MODULES = sorted(p for p in PACKAGE.rglob("*.py") if _layer(p) is not None)


@pytest.mark.parametrize("module", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_module_imports_upward(module):
    mine = LAYERS.index(_layer(module))
    for name in _imports(module):
        if not name.startswith("gradelastic_env."):
            if name == "gradelastic_env":
                pytest.fail(f"{module.name} imports the package root (use the layer's module)")
            continue
        layer = name.split(".")[1]
        if layer in LAYERS[:-1] or layer == "cli":
            assert LAYERS.index(layer) <= mine, f"{module.relative_to(PACKAGE)} imports {name}"


@pytest.mark.parametrize("module", sorted((PACKAGE / "sim").glob("*.py")), ids=lambda p: p.name)
def test_the_simulator_never_imports_gymnasium(module):
    assert not any(n.split(".")[0] == "gymnasium" for n in _imports(module))


@pytest.mark.parametrize("module", sorted((PACKAGE / "envs").glob("*.py")), ids=lambda p: p.name)
def test_the_envs_never_call_a_kernel(module):
    kernels = ("elastic", "contact", "self_contact", "advance")
    bad = [n for n in _imports(module)
           if n.startswith("gradelastic_env.sim.") and n.split(".")[2] in kernels]
    assert not bad, bad


def test_fused_kernels_are_keyed_on_their_callees_sources():
    from gradelastic_env.bench import baselines
    from gradelastic_env.sim import advance, batch
    from gradelastic_env.sim.numba_cache import cache_stamp

    for kernel, callees in ((advance.advance, {"elastic.py", "contact.py", "self_contact.py"}),
                            (advance.advance_parallel, {"elastic.py", "contact.py", "self_contact.py"}),
                            (advance._elements, {"elastic.py"}),
                            (advance.advance_batch_parallel, {"elastic.py", "contact.py"}),
                            (batch._plan, {"stepping.py"}),
                            (baselines._advance, {"contact.py", "elastic.py"})):
        stamp = cache_stamp(kernel)
        names = {entry[0] for entry in stamp[1:]}
        assert callees <= names, (kernel, stamp)
