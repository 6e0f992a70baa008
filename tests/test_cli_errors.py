"""The command line on bad input: exit status 2, the key on stderr, no traceback, no output.

Only the error paths are tested here; a valid run needs the solver (see the example tests).
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

import mpmx
from mpmx import cli
from mpmx.errors import InputError, SolverError

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "examples" / "contact_cube" / "input_data.json"
CUBE_STL = (ROOT / "meshes" / "cube.stl").read_bytes()  # a closed surface: the loader reads it


def write_case(folder: Path, data: Any) -> Path:
    """folder/input_data.json (str data verbatim) with a cube.stl beside it."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "cube.stl").write_bytes(CUBE_STL)
    path = folder / "input_data.json"
    path.write_text(data if isinstance(data, str) else json.dumps(data, indent=4))
    return path


def run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mpmx", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=120)


def _tutorial() -> dict:
    return json.loads(TUTORIAL.read_text())


def _without_mesh() -> dict:
    data = _tutorial()
    del data["Mesh"]
    return data


def _misspelt() -> dict:
    data = _tutorial()
    data["Mesh"]["dx refine"] = data["Mesh"].pop("dx refined")
    return data


def _missing_stl() -> dict:
    data = _tutorial()
    data["Rigid body"]["geometry"] = "no_such_body.stl"
    return data


def _bad_nu() -> dict:
    data = _tutorial()
    data["Material"]["layers"][0]["assigned material properties"]["nu"] = 0.5
    return data


def _huge_mesh() -> dict:
    data = _tutorial()
    data["Mesh"].update({f"domain size {a}": 800.0 for a in "xyz"})  # 2000^3 cells
    return data


def _gimps_not_whole() -> dict:
    data = _tutorial()
    data["Initial GIMP distribution"]["Initial GIMP distribution z"] = 0.7
    return data


def _sand(**props) -> dict:
    """The tutorial's cube as Drucker-Prager sand with ``props``."""
    data = _tutorial()
    data["Material"]["layers"][0].update({"type": "DruckerPrager", "assigned material properties": {
        "E": 1e6, "nu": 0.2, "friction angle": 30.0, **props}})
    return data


BAD_FILES = {
    "malformed JSON": ('{"Mesh": {"dx refined": 0.4\n', "malformed JSON at line 2"),
    "missing block": (_without_mesh(), "Mesh: required block is missing"),
    "misspelt key": (_misspelt(), "Mesh.dx refine: unknown key; did you mean 'dx refined'?"),
    "missing STL": (_missing_stl(), "Rigid body.geometry: file 'no_such_body.stl' not found"),
    "bad nu": (_bad_nu(), "Material.layers[0].assigned material properties.nu:"),
    "too big for memory": (_huge_mesh(), "Mesh, Initial GIMP distribution: the run (8e+09 cells"),
    "GIMPs not whole spacings": (_gimps_not_whole(), "Initial GIMP distribution.Initial GIMP "
                                 "distribution z: 0.7 is not a whole number of GIMP spacings"),
    "dilation above friction": (_sand(**{"dilation angle": 40.0}), "Material.layers[0].assigned "
                                "material properties.dilation angle: 40 degrees is above the "
                                "friction angle (30 degrees)"),
}


@pytest.mark.parametrize("data, expected", BAD_FILES.values(), ids=BAD_FILES.keys())
def test_bad_input_exits_2(tmp_path: Path, data: Any, expected: str) -> None:
    path = write_case(tmp_path / "case", data)
    result = run_cli("run", str(path), cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert "mpmx: error: " in result.stderr and expected in result.stderr
    assert "Traceback" not in result.stderr + result.stdout
    assert not (tmp_path / "case" / "output").exists()
    assert not (tmp_path / "output").exists()


def test_open_stl_exits_2_before_any_work(tmp_path: Path) -> None:
    import trimesh

    path = write_case(tmp_path / "case", _tutorial())
    cube = trimesh.load(ROOT / "meshes" / "cube.stl", force="mesh")
    trimesh.Trimesh(cube.vertices, cube.faces[:-1], process=False).export(
        tmp_path / "case" / "cube.stl")
    result = run_cli("run", str(path), cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert "Rigid body.geometry: " in result.stderr and "not watertight" in result.stderr
    assert "Traceback" not in result.stderr + result.stdout
    assert not (tmp_path / "case" / "output").exists()


def test_missing_input_file_exits_2(tmp_path: Path) -> None:
    result = run_cli("run", "nothing.json", cwd=tmp_path)
    assert result.returncode == 2
    assert "nothing.json: input file not found" in result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize("args", [[], ["run"], ["walk", "x.json"], ["run", "x.json", "--bogus"]])
def test_usage_errors_exit_2(tmp_path: Path, args: list[str]) -> None:
    result = run_cli(*args, cwd=tmp_path)
    assert result.returncode == 2
    assert "usage: mpmx" in result.stderr and "Traceback" not in result.stderr


def test_version(tmp_path: Path) -> None:
    result = run_cli("--version", cwd=tmp_path)
    assert result.returncode == 0 and result.stdout.strip() == f"mpmx {mpmx.__version__}"


# --- the exit statuses of main(), with mpmx.run replaced -----------------------------------

@pytest.fixture
def valid_input(tmp_path: Path) -> Path:
    return write_case(tmp_path, _tutorial())


def _raising(exc: BaseException):
    def run(*args: Any, **kwargs: Any) -> None:
        raise exc
    return run


def test_main_passes_the_options_to_run(valid_input: Path, monkeypatch) -> None:
    calls = []
    monkeypatch.setattr(mpmx, "run", lambda *a, **k: calls.append((a, k)))
    assert cli.main(["run", str(valid_input), "--output-dir", "res", "--quiet"]) == 0
    assert cli.main(["run", str(valid_input), "--restart", "output/checkpoint_5", "-v"]) == 0
    assert calls == [((str(valid_input),), {"output_dir": "res", "quiet": True, "restart": None,
                                            "verbose": False}),
                     ((str(valid_input),), {"output_dir": None, "quiet": False,
                                            "restart": "output/checkpoint_5", "verbose": True})]


@pytest.mark.parametrize("exc, status, prefix", [
    (InputError("Rigid body.geometry: unreadable STL"), 2, "mpmx: error: Rigid body.geometry"),
    (SolverError("increment 3 did not converge"), 3, "mpmx: solver failure: increment 3"),
    (KeyboardInterrupt(), 130, "mpmx: interrupted"),
])
def test_main_exit_statuses(valid_input: Path, monkeypatch, capsys, exc: BaseException,
                            status: int, prefix: str) -> None:
    monkeypatch.setattr(mpmx, "run", _raising(exc))
    assert cli.main(["run", str(valid_input)]) == status
    err = capsys.readouterr().err
    assert err.startswith(prefix) and "Traceback" not in err


def test_main_unexpected_error_shows_traceback(valid_input: Path, monkeypatch, capsys) -> None:
    monkeypatch.setattr(mpmx, "run", _raising(RuntimeError("boom")))
    assert cli.main(["run", str(valid_input)]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "RuntimeError: boom" in err


def test_main_reports_every_problem(tmp_path: Path, capsys) -> None:
    data = _bad_nu()
    data["Solver"]["number of increments"] = 0
    assert cli.main(["run", str(write_case(tmp_path, data))]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("mpmx: error: ")
    assert len(err) == 2 and any("Solver.number of increments" in line for line in err)


def test_k0_state_outside_the_yield_surface_exits_2_with_one_line(tmp_path: Path) -> None:
    data = _sand(density=2000.0, K0=0.25)
    data["Solver"].update({"initial stress": "K0", "gravity z": -9.81})
    result = run_cli("run", str(write_case(tmp_path / "case", data)), cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    [line] = result.stderr.splitlines()
    assert line.startswith("mpmx: error: Material.layers[0].assigned material properties.K0: 0.25 "
                           "puts the initial stress outside the Drucker-Prager yield surface"), line
    assert not (tmp_path / "case" / "output").exists()
