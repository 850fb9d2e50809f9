"""The package as a user installs it: a wheel built from the sources holds the scene
files, and every registered id is made and stepped from the unpacked wheel alone,
with this checkout off ``sys.path`` and none of the extras importable (the core
install); a window asked for without pygame names the ``pip install`` line."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCENES = sorted(p.name for p in (ROOT / "gradelastic_env" / "envs" / "scenes").glob("*.yaml"))

STEP_EVERY_ID = """
import sys
repo, site = sys.argv[1], sys.argv[2]
# off the path: the checkout itself and the editable install's finder (the venv may
# live inside the checkout, so only the checkout's own folder is dropped)
sys.path[:] = [p for p in sys.path if p not in ("", ".", repo)]
sys.meta_path[:] = [f for f in sys.meta_path if not type(f).__module__.startswith("__editable__")]


class NoExtras:
    # the core install: none of the extras' modules can be imported

    blocked = ("stable_baselines3", "torch", "tensorboard", "tqdm", "rich", "moviepy",
               "matplotlib", "pygame", "skfem")

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in self.blocked:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None


sys.meta_path.insert(0, NoExtras())
import gymnasium as gym
import numpy as np

import gradelastic_env
from gradelastic_env.extras import MissingExtra
from gradelastic_env.envs.scene import scene_names

assert gradelastic_env.__file__.startswith(site), gradelastic_env.__file__
assert not any(p == repo for p in sys.path)
for env_id in gradelastic_env.ENV_IDS:
    env = gym.make(env_id)
    module = sys.modules[type(env.unwrapped).__module__]
    assert module.__file__.startswith(site), module.__file__
    obs, info = env.reset(seed=0)
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs) and np.isfinite(reward)
    print(env_id, info["elements"], info["substeps"])
env = gym.make(gradelastic_env.ENV_IDS[0], render_mode="human")
try:
    env.reset(seed=0)
except MissingExtra as exc:
    assert "pip install 'gradelastic_env[viewer]'" in str(exc), exc
else:
    raise AssertionError("a window without pygame did not name the extra")
print("scenes", " ".join(scene_names()))
"""


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """``pip wheel --no-deps`` of a copy of the sources (the checkout stays clean)."""
    base = tmp_path_factory.mktemp("wheel")
    src = base / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    shutil.copytree(ROOT / "gradelastic_env", src / "gradelastic_env",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc"))
    out = base / "dist"
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet",
                           "-w", str(out), str(src)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    (path,) = out.glob("gradelastic_env-*.whl")
    return path


def test_wheel_holds_the_package_and_its_scene_files(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    assert {f"gradelastic_env/envs/scenes/{s}" for s in SCENES} <= names
    assert SCENES, "no scene files in the checkout"
    for module in ("sim/world.py", "envs/base.py", "bench/perf.py", "cli.py"):
        assert f"gradelastic_env/{module}" in names
    assert not any(n.startswith(("agents/", "tests/", "configs/")) for n in names)
    assert not any(n.endswith((".nbi", ".nbc")) for n in names)


def test_every_id_makes_and_steps_from_the_unpacked_wheel(wheel, tmp_path):
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(site)
    proc = subprocess.run([sys.executable, "-c", STEP_EVERY_ID, str(ROOT), str(site)],
                          cwd=tmp_path, env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    import gradelastic_env

    assert [line.split()[0] for line in lines[:-1]] == list(gradelastic_env.ENV_IDS)
    assert lines[-1].split()[1:] == [s[: -len(".yaml")] for s in SCENES]
