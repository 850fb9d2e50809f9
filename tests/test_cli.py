"""The ``gradelastic mesh`` command line: output formats and one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from gradelastic_env.cli import main


def test_mesh_json_prints_the_reduced_sphere(capsys):
    assert main(["mesh", "--shape", "ball", "--dim", "3", "--size", "10", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["dim"] == 3 and out["voxels"] == 552 and out["elements"] == 74
    assert out["elements_per_level"] == [66, 8]
    assert out["vertices"] > out["surface_vertices"] > 0


def test_mesh_table_and_png(tmp_path, capsys):
    png = tmp_path / "m.png"
    assert main(["mesh", "--shape", "star", "--size", "24", "--grade", "1", "--png", str(png)]) == 0
    out = capsys.readouterr().out
    assert "elements" in out and "elements_per_level" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000


def test_mesh_from_npy_with_threshold(tmp_path, capsys):
    ct = np.zeros((6, 6, 6))
    ct[1:5, 1:5, 1:5] = 300.0
    np.save(tmp_path / "ct.npy", ct)
    assert main(["mesh", "--voxels", str(tmp_path / "ct.npy"), "--threshold", "100", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["voxels"] == 64


def test_disconnected_pieces_are_reported(tmp_path, capsys):
    grid = np.zeros((6, 6), dtype=np.uint8)
    grid[0:2, 0:2] = 1
    grid[4:6, 4:6] = 1
    np.save(tmp_path / "two.npy", grid)
    assert main(["mesh", "--voxels", str(tmp_path / "two.npy"), "--json"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["bodies"] == 2
    assert "2 separate bodies" in captured.err


@pytest.mark.parametrize(
    "argv,match",
    [
        (["mesh", "--shape", "blob"], "invalid choice"),
        (["mesh", "--shape", "ball", "--size", "1"], "size must be an integer >= 2"),
        (["mesh", "--shape", "star", "--dim", "3"], "2D only"),
        (["mesh", "--voxels", "nowhere.npy"], "not found"),
        (["mesh", "--shape", "ball", "--grade", "-1"], "integer >= 0"),
        (["mesh", "--shape", "ball", "--dim", "3", "--png", "x.png"], "2D meshes only"),
        (["mesh"], "required"),
        (["play", "--set", "frameskip=4", "--steps", "1"], "--set: PushEnv.__init__() got an unexpected"),
        (["play", "--set", "damping=-1", "--steps", "1"], "damping must be a finite number >= 0"),
    ],
)
def test_bad_input_exits_2_with_one_line(argv, match):
    proc = subprocess.run(
        [sys.executable, "-m", "gradelastic_env.cli", *argv], capture_output=True, text=True
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and match in lines[0], proc.stderr
