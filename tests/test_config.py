"""The input file: the tutorial's input_data.json loads as is; every bad input names its key."""
from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any, Callable

import pytest

from mpmx.config import load_config, resolve_file
from mpmx.config import loader
from mpmx.config.input_page import schema_markdown
from mpmx.config.key_types import Key, Ref
from mpmx.config.schema import SCHEMA
from mpmx.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "examples" / "contact_cube" / "input_data.json"
CUBE_STL = (ROOT / "meshes" / "cube.stl").read_bytes()  # a closed surface: the loader reads it


@pytest.fixture
def tutorial() -> dict[str, Any]:
    """The tutorial's input, as parsed JSON."""
    return json.loads(TUTORIAL.read_text())


def write_case(folder: Path, data: Any, *, stl: bool = True) -> Path:
    """Write ``data`` as folder/input_data.json (str data verbatim) and a cube.stl beside it."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "input_data.json"
    path.write_text(data if isinstance(data, str) else json.dumps(data, indent=4))
    if stl:
        (folder / "cube.stl").write_bytes(CUBE_STL)
    return path


def problems(path: Path) -> list[str]:
    """The lines of the InputError that loading ``path`` must raise."""
    with pytest.raises(InputError) as info:
        load_config(path)
    return str(info.value).splitlines()


# --- the tutorial -------------------------------------------------------------------------

def test_tutorial_loads_and_defaults_are_filled(tmp_path: Path, tutorial: dict) -> None:
    config = load_config(write_case(tmp_path, tutorial))

    assert config["_input_path"] == tmp_path / "input_data.json"
    assert config["_input_dir"] == tmp_path
    assert config["Mesh"] == {"domain size x": 0.8, "domain size y": 0.8, "domain size z": 0.8,
                              "dx refined": 0.4, "domain origin x": 0.0,
                              "domain origin y": 0.0, "domain origin z": 0.0,
                              "adaptivity": "none", "base element size": None,
                              "refinement buffer": 0.0, "refinement layers": 0}
    gimps = config["Initial GIMP distribution"]
    assert gimps["GIMPs per element"] == 2
    assert [gimps[f"Initial GIMP distribution origin {a}"] for a in "xyz"] == [0.0, 0.0, 0.0]
    assert config["Boundary conditions"]["pos z-plane"] == "free"
    assert config["Boundary conditions"]["neg z-plane"] == "roller"
    assert config["Boundary conditions"]["z dof"] == "free"
    layer = config["Material"]["layers"][0]
    assert layer["assigned material properties"] == {"E": 1e6, "nu": 0.0, "density": 0.0, "yield stress": 0.0,
                                                        "friction angle": 30.0, "dilation angle": 0.0,
                                                        "cohesion": 0.0, "K0": None}
    rigid = config["Rigid body"]
    # the new keys keep the tutorial's meaning: placed on top, frictionless, named by its file
    assert (rigid["name"], rigid["placement"], rigid["friction coefficient"],
            rigid["tangential penalty factor"]) == ("cube", "on top", 0.0, 1000.0)
    assert config["Rigid bodies"] is None and config["Stages"] is None
    assert config["Solver"]["initial stress"] == "none"
    assert rigid["geometry"] == str(tmp_path / "cube.stl")
    assert rigid["prescribed displacement x"] == 0.0
    assert rigid["prescribed displacement z"] == -0.2
    assert rigid["normal penalty factor"] == 1000.0
    assert isinstance(rigid["normal penalty factor"], float)
    solver = config["Solver"]
    assert solver["number of increments"] == 20
    assert (solver["tolerance"], solver["max iterations"], solver["ghost factor"],
            solver["ghost fill threshold"], solver["linear solver"],
            solver["max increment cuts"]) == (1e-9, 20, 0.1, 0.1, "auto", 8)
    assert rigid["penalty scaling"] == "GIMP stiffness"
    output = config["Output Data"]
    assert output["text data"] == "contact cube"
    assert output["output directory"] == str(tmp_path / "output")
    assert output["output every"] == 1
    assert not (tmp_path / "output").exists()  # loading creates nothing


@pytest.mark.skipif(not any((d / "cube.stl").is_file()
                            for d in (TUTORIAL.parent, ROOT / "meshes")),
                    reason="cube.stl is not shipped yet")
def test_tutorial_example_loads_in_place() -> None:
    config = load_config(TUTORIAL)
    assert Path(config["Rigid body"]["geometry"]).is_file()


def test_absent_optional_blocks(tmp_path: Path, tutorial: dict) -> None:
    for name in ("Boundary conditions", "Rigid body", "Output Data"):
        del tutorial[name]
    config = load_config(write_case(tmp_path, tutorial, stl=False))
    assert config["Rigid body"] is None
    assert set(config["Boundary conditions"].values()) == {"free"}
    assert config["Output Data"] == {"vtu data": "yes", "vtk data": "yes", "csv data": "no", "text data": "none",
                                     "output directory": str(tmp_path / "output"),
                                     "output every": 1, "checkpoint every": 0}


def test_gimp_origin_defaults_to_mesh_origin(tmp_path: Path, tutorial: dict) -> None:
    tutorial["Mesh"].update({"domain origin x": 1.0, "domain origin y": -2, "domain origin z": 3})
    tutorial["Initial GIMP distribution"]["Initial GIMP distribution origin z"] = 3.4
    tutorial["Initial GIMP distribution"]["Initial GIMP distribution z"] = 0.4
    gimps = load_config(write_case(tmp_path, tutorial))["Initial GIMP distribution"]
    assert [gimps[f"Initial GIMP distribution origin {a}"] for a in "xyz"] == [1.0, -2.0, 3.4]


def test_integral_float_is_an_integer(tmp_path: Path, tutorial: dict) -> None:
    tutorial["Solver"]["number of increments"] = 20.0
    value = load_config(write_case(tmp_path, tutorial))["Solver"]["number of increments"]
    assert value == 20 and isinstance(value, int)


def test_paths_relative_to_the_input_folder(tmp_path: Path, tutorial: dict,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "bodies").mkdir()
    (tmp_path / "bodies" / "punch.stl").write_bytes(CUBE_STL)
    tutorial["Rigid body"]["geometry"] = "../bodies/punch.stl"
    tutorial["Output Data"]["output directory"] = "../results"
    monkeypatch.chdir(ROOT)  # the current folder plays no part
    config = load_config(write_case(tmp_path / "case", tutorial, stl=False))
    assert config["Rigid body"]["geometry"] == str(tmp_path / "bodies" / "punch.stl")
    assert config["Output Data"]["output directory"] == str(tmp_path / "results")


def test_geometry_falls_back_to_the_meshes_folder(tmp_path: Path, tutorial: dict,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    shipped = tmp_path / "meshes"
    shipped.mkdir()
    (shipped / "cube.stl").write_bytes(CUBE_STL)
    monkeypatch.setattr(loader, "meshes_dir", lambda: shipped)
    config = load_config(write_case(tmp_path / "case", tutorial, stl=False))
    assert config["Rigid body"]["geometry"] == str(shipped / "cube.stl")


def test_resolve_file(tmp_path: Path) -> None:
    (tmp_path / "a.stl").write_bytes(CUBE_STL)
    assert resolve_file("a.stl", tmp_path) == tmp_path / "a.stl"
    assert resolve_file(tmp_path / "a.stl", "/nowhere") == tmp_path / "a.stl"
    with pytest.raises(InputError) as info:
        resolve_file("b.stl", tmp_path, key="Rigid body.geometry")
    message = str(info.value)
    assert message.startswith("Rigid body.geometry: file 'b.stl' not found")
    assert str(tmp_path) in message and str(loader.meshes_dir()) in message


# --- bad input: one problem each ----------------------------------------------------------

def _set(block: str, key: str, value: Any) -> Callable[[dict], None]:
    def edit(data: dict) -> None:
        data[block][key] = value
    return edit


def _set_property(key: str, value: Any) -> Callable[[dict], None]:
    def edit(data: dict) -> None:
        data["Material"]["layers"][0]["assigned material properties"][key] = value
    return edit


def _rename(block: str, old: str, new: str) -> Callable[[dict], None]:
    def edit(data: dict) -> None:
        data[block][new] = data[block].pop(old)
    return edit


E_PATH = "Material.layers[0].assigned material properties.E"
NU_PATH = "Material.layers[0].assigned material properties.nu"
GIMP = "Initial GIMP distribution"

BAD = {
    "missing block": (lambda d: d.pop("Mesh"), "Mesh: required block is missing"),
    "missing key": (lambda d: d["Solver"].pop("number of increments"),
                    "Solver.number of increments: required key is missing"),
    "misspelt key": (_rename("Mesh", "dx refined", "dx refine"),
                     "Mesh.dx refine: unknown key; did you mean 'dx refined'?"),
    "misspelt block": (lambda d: d.update({"Solvers": d.pop("Solver")}),
                       "Solvers: unknown block; did you mean 'Solver'?"),
    "missing STL": (_set("Rigid body", "geometry", "no_such_body.stl"),
                    "Rigid body.geometry: file 'no_such_body.stl' not found"),
    "not an STL": (_set("Rigid body", "geometry", "cube.obj"),
                   "Rigid body.geometry: expected a non-empty string ending in '.stl'"),
    "zero dx": (_set("Mesh", "dx refined", 0), "Mesh.dx refined: expected a number > 0, got 0"),
    "negative dx": (_set("Mesh", "dx refined", -0.4),
                    "Mesh.dx refined: expected a number > 0, got -0.4"),
    "negative E": (_set_property("E", -1.0), f"{E_PATH}: expected a number > 0, got -1.0"),
    "nu = 0.5": (_set_property("nu", 0.5),
                 f"{NU_PATH}: expected a number > -1 and < 0.5, got 0.5"),
    "NaN": (_set_property("E", math.nan), f"{E_PATH}: expected a number > 0, got NaN"),
    "Infinity": (_set_property("E", math.inf), f"{E_PATH}: expected a number > 0, got Infinity"),
    "bool for number": (_set("Mesh", "domain size x", True),
                        "Mesh.domain size x: expected a number > 0, got true"),
    "string for number": (_set("Mesh", "domain size x", "0.8"),
                          "Mesh.domain size x: expected a number > 0, got '0.8'"),
    "non-integral integer": (_set("Solver", "number of increments", 2.5),
                             "Solver.number of increments: expected an integer between 1 and "
                             "1000000, got 2.5"),
    "wrong choice": (_set("Boundary conditions", "neg x-plane", "rollers"),
                     "Boundary conditions.neg x-plane: expected one of 'roller', 'fixed', 'free', "
                     "got 'rollers'; did you mean 'roller'?"),
    "wrong solver": (_set("Solver", "linear solver", "petsc"),
                     "Solver.linear solver: expected one of 'auto', 'mumps', 'superlu_dist', "
                     "'petsc-lu', 'mumps-reuse', 'superlu_dist-reuse', 'petsc-lu-reuse', "
                     "'cg-gamg', 'gamg-reuse', 'cg-gmg', 'gmg-reuse', got 'petsc'"),
    "block not an object": (lambda d: d.update({"Mesh": 5}),
                            "Mesh: expected an object {...}, got 5"),
    "empty layers": (_set("Material", "layers", []),
                     "Material.layers: expected a non-empty list [...], got a list of 0"),
    "layer count": (_set("Material", "number of layers", 2),
                    "Material.number of layers: 2, but 'layers' has 1 entry"),
    "domain not whole cells": (_set("Mesh", "domain size x", 0.9),
                               "Mesh.domain size x: 0.9 is not a whole number of cells of "
                               "'dx refined' = 0.4"),
    "domain below one cell": (_set("Mesh", "domain size y", 0.2),
                              "Mesh.domain size y: 0.2 is not a whole number of cells"),
    "GIMPs beyond mesh": (_set(GIMP, "Initial GIMP distribution z", 1.0),
                          f"{GIMP}.Initial GIMP distribution z: the GIMPs span [0, 1], beyond "
                          "the mesh: the mesh spans [0, 0.8] in z"),
    "GIMPs before mesh": (_set(GIMP, "Initial GIMP distribution origin x", -0.4),
                          f"{GIMP}.Initial GIMP distribution origin x: the GIMPs start at -0.4, "
                          "outside the mesh"),
    "GIMPs per element": (_set(GIMP, "GIMPs per element", 9),
                          f"{GIMP}.GIMPs per element: expected an integer between 1 and 8, "
                          "got 9"),
    "GIMPs not whole spacings": (_set(GIMP, "Initial GIMP distribution y", 0.7),
                                 f"{GIMP}.Initial GIMP distribution y: 0.7 is not a whole number "
                                 "of GIMP spacings: GIMP spacing 'dx refined' / 'GIMPs per "
                                 "element' = 0.2 (3.5 spacings)"),
    "GIMP box empty": (_set(GIMP, "Initial GIMP distribution x", 0.05),
                       f"{GIMP}.Initial GIMP distribution x: the GIMP box is empty: 0.05 is less "
                       "than one GIMP spacing"),
    "too many increments": (_set("Solver", "number of increments", 2_000_000),
                            "Solver.number of increments: expected an integer between 1 and "
                            "1000000, got 2000000"),
    "too many iterations": (_set("Solver", "max iterations", 10**6),
                            "Solver.max iterations: expected an integer between 1 and 1000"),
    "too many cuts": (_set("Solver", "max increment cuts", 1e300),
                      "Solver.max increment cuts: expected an integer between 0 and 40"),
    "huge integer": (_set("Solver", "number of increments", 10**400),
                     "Solver.number of increments: expected an integer between 1 and 1000000"),
    "two layers": (lambda d: d["Material"].update(
                       {"number of layers": 2, "layers": d["Material"]["layers"] * 2}),
                   "Material.layers[1].depth from: 0 m, but the layer above ends at 1e+30 m"),
    "mesh too far from 0": (_set("Mesh", "domain origin z", 1e12),
                            "Mesh.domain origin z: the mesh reaches 2.5e+12 cells of 'dx refined' "
                            "= 0.4 from 0 in z, more than 1e+09: its nodes cannot be resolved"),
    "infinitely many cells": (_set("Mesh", "dx refined", 1e-320),
                              "Mesh.domain size x: the mesh reaches inf cells"),
    "NUL in geometry": (_set("Rigid body", "geometry", "cu\0be.stl"),
                        "Rigid body.geometry: 'cu\\x00be.stl' contains a NUL character"),
    "unknown ~user": (_set("Rigid body", "geometry", "~no_such_user_mpmx/cube.stl"),
                      "Rigid body.geometry: cannot expand '~' in '~no_such_user_mpmx/cube.stl'"),
    "name too long": (_set("Rigid body", "geometry", "c" * 5000 + ".stl"),
                      "Rigid body.geometry: file 'ccc"),
    "output folder is a file": (_set("Output Data", "output directory", "cube.stl"),
                                "Output Data.output directory: '"),
    "output folder under a file": (_set("Output Data", "output directory", "cube.stl/out"),
                                   "Output Data.output directory: cannot make the folder '"),
    "NUL in output folder": (_set("Output Data", "output directory", "out\0put"),
                             "Output Data.output directory: 'out\\x00put' contains a NUL "
                             "character"),
    # several bodies, stages, friction, K0
    "both body keys": (lambda d: d.update({"Rigid bodies": [dict(d["Rigid body"])]}),
                       "Rigid bodies: give either 'Rigid body' (one body) or 'Rigid bodies'"),
    "two bodies, one name": (lambda d: d.update({"Rigid bodies": [dict(d.pop("Rigid body"), name="punch"),
                                                                 dict(geometry="cube.stl", name="punch")]}),
                             "Rigid bodies[1].name: 'punch' is the name of another rigid body"),
    "body in a list": (lambda d: d.update({"Rigid bodies": [dict(d.pop("Rigid body"), geometry="nope.stl")]}),
                       "Rigid bodies[0].geometry: file 'nope.stl' not found"),
    "negative friction": (_set("Rigid body", "friction coefficient", -0.1),
                          "Rigid body.friction coefficient: expected a number >= 0, got -0.1"),
    "bad placement": (_set("Rigid body", "placement", "on the top"),
                      "Rigid body.placement: expected one of 'on top', 'as given', got 'on the top'"),
    "displacement with stages": (lambda d: d.update({"Stages": [{"number of increments": 2}]}),
                                 "Rigid body.prescribed displacement z: with 'Stages' each stage"),
    "stage moves a missing body": (lambda d: (d["Rigid body"].pop("prescribed displacement z"), d.update(
        {"Stages": [{"rigid bodies": [{"displacement z": -0.1}, {"displacement z": -0.1}]}]})),
        "Stages[0].rigid bodies: 2 entries, but there is 1 rigid body"),
    "stage key misspelt": (lambda d: d.update({"Stages": [{"gravity factr": 1.0}]}),
                           "Stages[0].gravity factr: unknown key; did you mean 'gravity factor'?"),
    "empty stages": (lambda d: d.update({"Stages": []}),
                     "Stages: expected a non-empty list [...], got a list of 0"),
    "K0 without gravity": (_set("Solver", "initial stress", "K0"),
                           "Solver.initial stress: 'K0' needs gravity along -z"),
    "K0 with neo-Hookean": (lambda d: (d["Solver"].update({"initial stress": "K0", "gravity z": -9.81}),
                                       d["Material"]["layers"][0].update({"type": "NeoHookean"})),
                            "Material.layers[0].type: 'K0' initial stress needs a Hencky-based model"),
    "negative K0": (_set_property("K0", -0.5), "Material.layers[0].assigned material properties.K0: "
                    "expected a number > 0, got -0.5"),
    "F-bar typo": (_set("Solver", "F-bar", "true"), "Solver.F-bar: expected one of 'yes', 'no'"),
    "dilation above friction": (lambda d: d["Material"]["layers"][0].update(
        {"type": "DruckerPrager", "assigned material properties": {
            "E": 1e6, "nu": 0.3, "friction angle": 30.0, "dilation angle": 35.0}}),
        "Material.layers[0].assigned material properties.dilation angle: 35 degrees is above the "
        "friction angle (30 degrees); expected at most the friction angle"),
    "dilation above the default friction": (lambda d: d["Material"]["layers"][0].update(
        {"type": "DruckerPrager", "assigned material properties": {"E": 1e6, "nu": 0.3, "dilation angle": 31}}),
        "Material.layers[0].assigned material properties.dilation angle: 31 degrees is above the "
        "friction angle (30 degrees)"),
}


@pytest.mark.parametrize("edit, expected", BAD.values(), ids=BAD.keys())
def test_bad_input_names_the_key(tmp_path: Path, tutorial: dict, edit: Callable[[dict], None],
                                 expected: str) -> None:
    edit(tutorial)
    found = problems(write_case(tmp_path, tutorial))
    assert any(line.startswith(expected) for line in found), found
    assert all(line.count("expected one of") <= 1 for line in found), found  # the choices once
    assert not (tmp_path / "output").exists()


def test_domain_size_within_tolerance_is_whole(tmp_path: Path, tutorial: dict) -> None:
    tutorial["Mesh"].update({"domain size x": 0.3, "dx refined": 0.1,
                             "domain size y": 0.7, "domain size z": 0.7000000000001})
    tutorial[GIMP].update({f"Initial GIMP distribution {a}": 0.3 for a in "xyz"})
    load_config(write_case(tmp_path, tutorial))


def test_malformed_json_gives_line_and_column(tmp_path: Path) -> None:
    path = write_case(tmp_path, '{\n    "Mesh": {\n        "dx refined": 0.4\n        "x": 1\n')
    [line] = problems(path)
    assert line.startswith(f"{path}: malformed JSON at line 4, column 9:")


def test_trailing_comma_hint(tmp_path: Path) -> None:
    [line] = problems(write_case(tmp_path, '{"Mesh": {"dx refined": 0.4,}}'))
    assert "line 1, column 29" in line and "comma before the closing bracket" in line


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nothing.json"
    assert problems(path) == [f"{path}: input file not found"]


def test_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "input_data.json"
    path.write_bytes(b'{"Mesh": "\xff"}')
    assert problems(path) == [f"{path}: not a UTF-8 text file (invalid start byte at byte 10)"]


def test_input_is_a_folder(tmp_path: Path) -> None:
    assert problems(tmp_path) == [f"{tmp_path}: is a folder, not an input file"]


def test_integer_literal_too_long(tmp_path: Path, tutorial: dict) -> None:
    text = json.dumps(tutorial).replace('"number of increments": 20',
                                        '"number of increments": ' + "9" * 5000)
    [line] = problems(write_case(tmp_path, text))
    assert line.startswith(f"{tmp_path / 'input_data.json'}: malformed JSON: ") and \
        "integer string conversion" in line, line


def test_nested_too_deeply(tmp_path: Path) -> None:
    [line] = problems(write_case(tmp_path, '{"Mesh": ' + "[" * 100_000 + "]" * 100_000 + "}"))
    assert line.endswith("malformed JSON: nested too deeply"), line


def test_bad_layer_entries(tmp_path: Path, tutorial: dict) -> None:
    layer = tutorial["Material"]["layers"][0]
    layer["colour"] = "red"
    layer["assigned material properties"]["G"] = 1.0
    tutorial["Material"]["layers"].append(7)
    tutorial["Material"]["number of layers"] = 2
    assert problems(write_case(tmp_path, tutorial)) == [
        "Material.layers[0].assigned material properties.G: unknown key (expected one of "
        "'E', 'nu', 'density', 'yield stress', 'friction angle', 'dilation angle', 'cohesion', 'K0')",
        "Material.layers[0].colour: unknown key (expected one of 'type', 'empirical data', "
        "'depth from', 'depth to', 'assigned material properties')",
        "Material.layers[1]: expected an object {...}, got 7",
    ]


def test_top_level_not_an_object(tmp_path: Path) -> None:
    [line] = problems(write_case(tmp_path, "[1, 2]"))
    assert "the top level must be a JSON object" in line


def test_duplicate_key(tmp_path: Path, tutorial: dict) -> None:
    text = json.dumps(tutorial).replace('"dx refined": 0.4', '"dx refined": 0.4, "dx refined": 4')
    assert "Mesh.dx refined: key given more than once" in problems(write_case(tmp_path, text))


def test_several_errors_reported_together(tmp_path: Path, tutorial: dict) -> None:
    bad = copy.deepcopy(tutorial)
    bad["Mesh"]["dx refine"] = bad["Mesh"].pop("dx refined")
    bad["Material"]["layers"][0]["assigned material properties"]["nu"] = 0.5
    bad["Solver"]["solve type"] = "explicit"  # "dynamic" is valid since issue 16
    bad["Output Data"]["vtu data"] = True
    bad["Rigid body"]["geometry"] = "missing.stl"
    found = problems(write_case(tmp_path, bad))
    expected = ["Mesh.dx refine:", "Mesh.dx refined:", NU_PATH + ":", "Solver.solve type:",
                "Output Data.vtu data:", "Rigid body.geometry:"]
    assert len(found) == len(expected), found
    for start in expected:
        assert sum(line.startswith(start) for line in found) == 1, (start, found)


# --- the schema table and its documentation -----------------------------------------------

def _all_keys(fields: dict[str, Key], where: str = ""):
    for name, key in fields.items():
        path = f"{where}.{name}" if where else name
        yield path, key
        yield from _all_keys(key.fields, path)
        if key.item is not None:
            yield from _all_keys(key.item.fields, path + "[]")


def test_every_default_passes_its_own_check() -> None:
    for path, key in _all_keys(SCHEMA):
        assert key.description, path
        if key.required or key.kind in ("object", "list") or isinstance(key.default, Ref):
            continue
        if key.default is None:  # derived from other keys when absent: the text says how
            assert "absent:" in key.description, path
            continue
        assert loader._check_scalar(key.default, key) == key.default, path


def test_docs_are_up_to_date() -> None:
    docs = ROOT / "docs" / "input_format.md"
    assert docs.read_text() == schema_markdown(), (
        "docs/input_format.md is stale: run `python -m mpmx.config.input_page > "
        "docs/input_format.md`")


# --- the rigid body's STL file --------------------------------------------------------------

def _cube() -> "trimesh.Trimesh":
    import trimesh

    return trimesh.load(ROOT / "meshes" / "cube.stl", force="mesh")


def _stl_bytes(vertices, faces) -> bytes:
    import trimesh

    return trimesh.Trimesh(vertices, faces, process=False).export(file_type="stl")


def _open_cube() -> bytes:
    cube = _cube()
    return _stl_bytes(cube.vertices, cube.faces[:-1])


def _nan_cube() -> bytes:
    cube = _cube()
    vertices = cube.vertices.copy()
    vertices[0] = math.nan
    return _stl_bytes(vertices, cube.faces)


def _flat_cube() -> bytes:
    cube = _cube()
    return _stl_bytes(cube.vertices * [1.0, 1.0, 0.0], cube.faces)


BAD_STL = {
    "empty ASCII STL": (b"solid cube\nendsolid cube\n", "holds no triangles"),
    "binary junk": (bytes(range(256)) * 3, "holds no triangles"),
    "empty file": (b"", "holds no triangles"),
    "truncated binary STL": (CUBE_STL[:84 + 50 * 5 + 10], "holds no triangles"),
    "open surface": (_open_cube(), "is not a closed surface (not watertight)"),
    "NaN vertex": (_nan_cube(), "is not a closed surface"),
    "flat surface": (_flat_cube(), "is not a closed surface"),
}


@pytest.mark.parametrize("content, expected", BAD_STL.values(), ids=BAD_STL.keys())
def test_bad_stl_is_refused_when_loading(tmp_path: Path, tutorial: dict, content: bytes,
                                         expected: str) -> None:
    path = write_case(tmp_path, tutorial)
    (tmp_path / "cube.stl").write_bytes(content)
    [line] = problems(path)
    assert line.startswith(f"Rigid body.geometry: {tmp_path / 'cube.stl'}"), line
    assert expected in line, line
    assert not (tmp_path / "output").exists()


def test_stl_trimesh_cannot_read(tmp_path: Path, tutorial: dict,
                                 monkeypatch: pytest.MonkeyPatch) -> None:
    import trimesh

    def fail(*args: Any, **kwargs: Any) -> None:
        raise struct_error("unpack requires a buffer of 50 bytes")

    struct_error = type("error", (Exception,), {})
    monkeypatch.setattr(trimesh, "load", fail)
    [line] = problems(write_case(tmp_path, tutorial))
    assert line.startswith(f"Rigid body.geometry: cannot read STL file {tmp_path / 'cube.stl'}: "
                           "error: unpack requires"), line


def test_stl_problem_accepts_the_shipped_cube() -> None:
    assert loader.stl_problem(ROOT / "meshes" / "cube.stl") is None


def test_stl_folder_is_not_a_file(tmp_path: Path, tutorial: dict) -> None:
    tutorial["Rigid body"]["geometry"] = "body.stl"
    path = write_case(tmp_path, tutorial)
    (tmp_path / "body.stl").mkdir()
    [line] = problems(path)
    assert line.startswith("Rigid body.geometry: file 'body.stl' not found"), line


def test_long_file_name_is_shortened(tmp_path: Path, tutorial: dict) -> None:
    tutorial["Rigid body"]["geometry"] = "c" * 5000 + ".stl"
    [line] = problems(write_case(tmp_path, tutorial))
    assert len(line) < 400 and "ccc...ccc" in line and line.endswith(str(loader.meshes_dir()))


def test_missing_output_folder_is_fine_and_not_made(tmp_path: Path, tutorial: dict) -> None:
    tutorial["Output Data"]["output directory"] = "a/b/c"
    config = load_config(write_case(tmp_path, tutorial))
    assert config["Output Data"]["output directory"] == str(tmp_path / "a" / "b" / "c")
    assert not (tmp_path / "a").exists()


# --- memory ---------------------------------------------------------------------------------

def test_memory_estimate_of_the_tutorial(tmp_path: Path, tutorial: dict) -> None:
    from mpmx import resources

    config = load_config(write_case(tmp_path, tutorial))
    est = resources.estimate(config)
    # 2x2x2 cells of 0.4 m, 2 GIMPs per cell edge in a 0.8 m box: 4^3 GIMPs, 3 x 3^3 dofs
    assert (est.cells, est.n_dofs, est.n_gimps) == (8, 81, 64)
    # auto factorises every matrix of 81 dofs (MUMPS): its factor is at most dense, 81^2 entries
    # of 10 bytes, and it factorises a kept copy of the matrix (12 bytes per entry: value, column)
    matrix = min(81 * 375, 81 * 81) * 16
    expected = 1.5 * (64 * 1024 + 64 * 81 * 81 * 8 + matrix + 81 * 81 * 10 + 81 * 81 * 12)
    assert est.solver == "mumps" and est.solver_bytes == 81 * 81 * 10 + 81 * 81 * 12
    assert resources.estimate_memory(config) == int(expected)
    resources.check_memory(config, available=int(expected) + 1)
    with pytest.raises(InputError) as info:
        resources.check_memory(config, available=int(expected) - 1)
    assert "linear solver mumps) needs about 0.00551 GB, this machine has 0.00551 GB available" in str(info.value)


def test_memory_counts_the_lu_fill_and_never_sends_a_direct_solver_what_does_not_fit(
        tmp_path: Path, tutorial: dict) -> None:
    """A 40^3-cell mesh (206,763 dofs): MUMPS's fill is the largest memory of the run; with
    less memory than it needs, the run takes the iterative path (and fits)."""
    from mpmx import resources, solver_model

    tutorial["Mesh"]["dx refined"] = 0.02
    tutorial[GIMP]["GIMPs per element"] = 1
    tutorial["Solver"]["linear solver"] = "mumps-reuse"
    config = load_config(write_case(tmp_path, tutorial))
    est = resources.estimate(config)
    assert est.n_dofs == 3 * 41**3 and est.solver == "mumps-reuse"
    factor = solver_model.factor_bytes(est.n_dofs)
    assert factor > est.matrix_bytes + est.state_bytes  # the fill dominates
    assert est.solver_bytes == pytest.approx(factor + solver_model.matrix_bytes(est.n_dofs)
                                             + 100 * 8 * est.n_dofs)
    short = int(0.5 * est.total_bytes)  # the factor does not fit
    small = resources.estimate(config, available=short)
    assert small.solver == "gmg-reuse" and small.total_bytes < short  # the uniform grid's multigrid
    resources.check_memory(config, available=short)  # fits on the iterative path: accepted
    choice = solver_model.choose("mumps-reuse", est.n_dofs, "mumps", short)
    assert choice.kind == "gamg-reuse" and "more than fits" in choice.note


def test_huge_mesh_is_refused_at_once(tmp_path: Path, tutorial: dict) -> None:
    import time
    import tracemalloc

    tutorial["Mesh"].update({f"domain size {a}": 800.0 for a in "xyz"})  # 2000^3 cells of 0.4
    path = write_case(tmp_path, tutorial)
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        [line] = problems(path)
        elapsed = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert line.startswith("Mesh, Initial GIMP distribution: the run (8e+09 cells, 2.4e+10 dofs, "
                           "64 GIMPs, linear solver cg-gmg) needs about 4.49e+05 GB, this "
                           "machine has "), line
    assert line.endswith(" GB available (MemAvailable in /proc/meminfo)"), line
    assert elapsed < 1.0 and peak < 50e6, (elapsed, peak)
    assert not (tmp_path / "output").exists()


def test_memory_of_a_dynamic_run_counts_the_mass_and_its_factor(tmp_path: Path, tutorial: dict) -> None:
    from mpmx import resources

    static = resources.estimate(load_config(write_case(tmp_path, tutorial)))
    assert static.mass_bytes == 0.0
    tutorial["Solver"].update({"solve type": "dynamic", "dt": 0.01, "final time": 0.1})
    tutorial["Solver"].pop("number of increments", None)
    tutorial["Material"]["layers"][0]["assigned material properties"]["density"] = 1000.0
    est = resources.estimate(load_config(write_case(tmp_path / "d", tutorial)))
    # the mass on the matrix's pattern twice (PETSc and local copies) and its LU (81^2 x 10 B)
    assert est.mass_bytes == 2 * min(81 * 375, 81 * 81) * 16 + 81 * 81 * 10
    assert est.total_bytes == pytest.approx(static.total_bytes + 1.5 * est.mass_bytes)


def test_memory_counts_the_gimps(tmp_path: Path, tutorial: dict) -> None:
    from mpmx import resources

    # 8^3 GIMPs per cell over 0.8 m: 16^3 GIMPs, the assembly chunk is full
    tutorial[GIMP]["GIMPs per element"] = 8
    est = resources.estimate(load_config(write_case(tmp_path, tutorial)))
    assert est.n_gimps == 16**3
    assert est.state_bytes == 16**3 * 1024
    assert est.assembly_bytes == 2048 * 81 * 81 * 8


def test_available_memory(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from mpmx import resources

    meminfo = tmp_path / "meminfo"
    meminfo.write_text("MemTotal:       24576000 kB\nMemFree:        1000 kB\n"
                       "MemAvailable:   2048 kB\n")
    monkeypatch.setattr(resources, "MEMINFO", meminfo)
    assert resources.available_memory() == 2048 * 1024
    meminfo.write_text("MemTotal: 1 kB\n")
    assert resources.available_memory() is None
    monkeypatch.setattr(resources, "MEMINFO", tmp_path / "absent")
    assert resources.available_memory() is None
    resources.check_memory({}, available=None)  # nothing to compare with: no check


def test_memory_is_checked_only_after_the_other_checks(tmp_path: Path, tutorial: dict) -> None:
    tutorial["Mesh"].update({f"domain size {a}": 800.0 for a in "xyz"})
    tutorial["Solver"]["tolerance"] = -1
    assert problems(write_case(tmp_path, tutorial)) == [
        "Solver.tolerance: expected a number > 0, got -1"]


@pytest.mark.parametrize("folder, expected", [
    ("output", "cannot make the folder '{tmp}/output': no permission to write in '{tmp}'"),
    (".", "cannot write in the folder '{tmp}' (no permission)"),
])
def test_output_folder_not_writable(tmp_path: Path, tutorial: dict,
                                    monkeypatch: pytest.MonkeyPatch, folder: str,
                                    expected: str) -> None:
    # as root every folder is writable, so the permission is faked
    real_access = loader.os.access
    monkeypatch.setattr(loader.os, "access",
                        lambda p, mode: False if Path(p) == tmp_path else real_access(p, mode))
    tutorial["Output Data"]["output directory"] = folder
    [line] = problems(write_case(tmp_path, tutorial))
    assert line == "Output Data.output directory: " + expected.format(tmp=tmp_path)


# --- deprecated keys (issue 13) ------------------------------------------------------------

def test_load_type_is_optional_and_only_noted(tmp_path: Path, tutorial: dict) -> None:
    """"load type" was required and never read: it may be left out, and when given (AMPSSIE
    inputs, the tutorial) it is checked, kept and noted as deprecated, never an error."""
    from mpmx.config import deprecation_notes

    config = load_config(write_case(tmp_path / "given", tutorial))
    assert config["Solver"]["load type"] == "rigid body displacement"
    [note] = deprecation_notes(config)
    assert note.startswith("Solver.load type: 'rigid body displacement' is deprecated and ignored")
    del tutorial["Solver"]["load type"]
    config = load_config(write_case(tmp_path / "absent", tutorial))
    assert config["Solver"]["load type"] is None and deprecation_notes(config) == []
    tutorial["Solver"]["load type"] = "gravty"
    assert problems(write_case(tmp_path / "typo", tutorial)) == [
        "Solver.load type: expected one of 'rigid body displacement', 'gravity', 'traction', got "
        "'gravty'; did you mean 'gravity'?"]
