"""Fuzzing the input: random mutations of the tutorial's input_data.json.

In process (hypothesis, a few hundred examples): :func:`mpmx.config.load_config` either returns
a config or raises :class:`~mpmx.errors.InputError`, never anything else, and never touches the
output folder. Through the command line (a few fixed seeds): the exit status is 0, 2 or 3,
never a traceback, never a hang.

The mutations (:func:`mutate`) draw from a :class:`random.Random`, so that hypothesis drives
them in process (``st.randoms()``, shrinkable) and a fixed seed drives them for the command
line. More examples, and fresh randomness, for a longer campaign::

    MPMX_FUZZ_EXAMPLES=20000 MPMX_FUZZ_RANDOM=1 .venv/bin/python -m pytest tests/test_fuzz_input.py
"""
from __future__ import annotations

import copy
import json
import math
import os
import random
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mpmx.config import load_config
from mpmx.config.schema import SCHEMA
from mpmx.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "examples" / "contact_cube" / "input_data.json"
TUTORIAL_DATA = json.loads(TUTORIAL.read_text())
CUBE_STL = (ROOT / "meshes" / "cube.stl").read_bytes()

EXAMPLES = int(os.environ.get("MPMX_FUZZ_EXAMPLES", "300"))
RANDOM = bool(os.environ.get("MPMX_FUZZ_RANDOM"))

# every key name the schema knows, for typos and for keys moved to the wrong block
KNOWN_NAMES: list[str] = []


def _collect(fields: dict) -> None:
    for name, key in fields.items():
        KNOWN_NAMES.append(name)
        _collect(key.fields)
        if key.item is not None:
            _collect(key.item.fields)


_collect(SCHEMA)

SPECIAL_NUMBERS: list[Any] = [
    math.nan, math.inf, -math.inf, 0, 0.0, -0.0, -1, -0.4, 1e-320, 5e-324, 1e-300, 1e300,
    1.7976931348623157e308, -1e308, 10**400, -(10**400), 2**63, 2**64 + 1, 10**6, 10**6 + 1,
    0.5, 0.49999999999, -0.99999999, 1e-9, 3, 7, 8, 9, 2.5, 1e15, 0.8000000001, 0.7999999999,
]
WRONG_STRINGS: list[str] = [
    "", " ", "\t", "yes ", "Yes", "no", "Roller", "rollers", "fixed", "free", "static ",
    "Elastic", "elastic", "contact cube", "none", "auto", "MUMPS", "petsc", "cube.stl",
    "cube.STL", "cube.stl ", " cube.stl", "../cube.stl", "./cube.stl", "meshes/cube.stl",
    "/", "/cube.stl", "/dev/null.stl", "/proc/self/mem.stl", "nonexistent.stl", "cube.obj",
    "~", "~/cube.stl", "~no_such_user_mpmx/cube.stl", "~no_such_user_mpmx", "a\0.stl",
    "out\0put", "x" * 300 + ".stl", "y" * 5000, "input_data.json", "cube.stl/out",
    "\ud800.stl", "\udcff", "é.stl", "日本.stl", "NaN", "Infinity", "1e3", "0.8", "-1",
    "true", "null", "{}", "[]", "\n", "\\", "%s%s%n", "'; DROP TABLE", ".", "..", "output",
    "output/", "output/../..", "con", "aux.stl",
]


def _random_string(rng: random.Random) -> str:
    if rng.random() < 0.7:
        return rng.choice(WRONG_STRINGS)
    alphabet = "abc xyz.-_/~\\\0\n\"'é日\ud800" + "".join(KNOWN_NAMES[:5])
    return "".join(rng.choice(alphabet) for _ in range(rng.randint(0, 40)))


def _random_json(rng: random.Random, depth: int = 0) -> Any:
    """A random JSON value: scalars of every type, lists and objects, sometimes nested."""
    kinds = ["null", "bool", "int", "float", "special", "string"]
    if depth < 3:
        kinds += ["list", "object"]
    kind = rng.choice(kinds)
    if kind == "null":
        return None
    if kind == "bool":
        return rng.random() < 0.5
    if kind == "int":
        return rng.randint(-10**6, 10**6)
    if kind == "float":
        return rng.uniform(-1e3, 1e3)
    if kind == "special":
        return rng.choice(SPECIAL_NUMBERS)
    if kind == "string":
        return _random_string(rng)
    if kind == "list":
        return [_random_json(rng, depth + 1) for _ in range(rng.randint(0, 3))]
    return {_random_key(rng): _random_json(rng, depth + 1) for _ in range(rng.randint(0, 3))}


def _random_key(rng: random.Random) -> str:
    r = rng.random()
    if r < 0.4:
        return rng.choice(KNOWN_NAMES)
    if r < 0.8:
        return _typo(rng, rng.choice(KNOWN_NAMES))
    return _random_string(rng)


def _typo(rng: random.Random, name: str) -> str:
    """``name`` with one slip of the keyboard (never the same string)."""
    for _ in range(10):
        i = rng.randrange(len(name) + 1) if name else 0
        kind = rng.choice(["drop", "swap", "insert", "case", "space", "replace", "plural"])
        if kind == "drop" and name:
            i = min(i, len(name) - 1)
            typo = name[:i] + name[i + 1:]
        elif kind == "swap" and len(name) > 1:
            i = min(i, len(name) - 2)
            typo = name[:i] + name[i + 1] + name[i] + name[i + 2:]
        elif kind == "insert":
            typo = name[:i] + rng.choice("abcdefghijklmnopqrstuvwxyz -_") + name[i:]
        elif kind == "case":
            typo = name.swapcase() if rng.random() < 0.5 else name.upper()
        elif kind == "space":
            typo = rng.choice([" " + name, name + " ", name.replace(" ", "  ", 1),
                               name.replace(" ", "_")])
        elif kind == "replace" and name:
            i = min(i, len(name) - 1)
            typo = name[:i] + rng.choice("qwertyuiop") + name[i + 1:]
        else:
            typo = name + "s"
        if typo != name:
            return typo
    return name + "x"


# ------------------------------------------------------------------------------------------
# Paths into the JSON document and the mutations
# ------------------------------------------------------------------------------------------

def _paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path (tuple of keys and indices) to a value below ``node``."""
    found = []
    if isinstance(node, dict):
        for k, v in node.items():
            found.append(prefix + (k,))
            found += _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            found.append(prefix + (i,))
            found += _paths(v, prefix + (i,))
    return found


def _parent(doc: Any, path: tuple) -> Any:
    for step in path[:-1]:
        doc = doc[step]
    return doc


def _pick(rng: random.Random, doc: Any, *, dict_parent: bool = False,
          numbers: bool = False) -> tuple | None:
    paths = _paths(doc)
    if dict_parent:
        paths = [p for p in paths if isinstance(_parent(doc, p), dict)]
    if numbers:
        paths = [p for p in paths if isinstance(_parent(doc, p)[p[-1]], (int, float))
                 and not isinstance(_parent(doc, p)[p[-1]], bool)]
    return rng.choice(paths) if paths else None


def _delete(rng, doc):
    path = _pick(rng, doc)
    if path is not None:
        del _parent(doc, path)[path[-1]]
    return doc


def _rename(rng, doc):
    path = _pick(rng, doc, dict_parent=True)
    if path is not None:
        parent = _parent(doc, path)
        parent[_typo(rng, path[-1])] = parent.pop(path[-1])
    return doc


def _replace(rng, doc, make: Callable[[random.Random], Any]):
    path = _pick(rng, doc)
    if path is not None:
        _parent(doc, path)[path[-1]] = make(rng)
    return doc


def _other_type(rng, doc):
    path = _pick(rng, doc)
    if path is not None:
        old = _parent(doc, path)[path[-1]]
        for _ in range(20):
            new = _random_json(rng)
            if type(new) is not type(old):
                break
        _parent(doc, path)[path[-1]] = new
    return doc


def _scale_number(rng, doc):
    """A plausible but inconsistent number: geometry that no longer fits, and the like."""
    path = _pick(rng, doc, numbers=True)
    if path is not None:
        parent = _parent(doc, path)
        factor = rng.choice([0.5, 2, 1.5, 0.75, 1.25, 3, 1e-3, 1e3, -1, 1 + 1e-12, 1 + 1e-6])
        try:
            parent[path[-1]] = parent[path[-1]] * factor
        except OverflowError:  # an int beyond float, times a float
            parent[path[-1]] = -parent[path[-1]]
    return doc


def _nested_junk(rng, doc):
    def junk(rng):
        value: Any = _random_json(rng)
        for _ in range(rng.randint(1, 60)):
            value = [value] if rng.random() < 0.5 else {_random_key(rng): value}
        return value
    return _replace(rng, doc, junk)


def _add_key(rng, doc):
    targets = [()] + [p for p in _paths(doc) if isinstance(_parent(doc, p)[p[-1]], dict)]
    where = rng.choice(targets)
    node = doc
    for step in where:
        node = node[step]
    node[_random_key(rng)] = _random_json(rng)
    return doc


def _move_key(rng, doc):
    """A known key put into another block."""
    blocks = [k for k, v in doc.items() if isinstance(v, dict)]
    path = _pick(rng, doc, dict_parent=True)
    if blocks and path is not None and len(path) >= 2:
        value = _parent(doc, path).pop(path[-1])
        doc[rng.choice(blocks)][path[-1]] = value
    return doc


TREE_MUTATIONS: list[Callable] = [
    _delete, _rename, _other_type, _scale_number, _nested_junk, _add_key, _move_key,
    lambda rng, doc: _replace(rng, doc, lambda r: r.choice(SPECIAL_NUMBERS)),
    lambda rng, doc: _replace(rng, doc, _random_string),
    lambda rng, doc: _replace(rng, doc, _random_json),
]


def _text_mutation(rng: random.Random, text: str) -> bytes:
    """Mutations of the JSON text itself."""
    kind = rng.choice(["truncate", "huge integer", "literal", "trailing comma", "duplicate",
                       "bom", "bytes", "empty", "delete char"])
    if kind == "truncate":
        return text[:rng.randrange(len(text))].encode()
    if kind == "huge integer":
        digits = rng.choice([20, 400, 4300, 4301, 10000])
        return text.replace("0.4", "4" * digits, 1).encode()
    if kind == "literal":
        return text.replace("0.8", rng.choice(["NaN", "Infinity", "-Infinity", "1e999", "-0",
                                               "00.8", ".8", "0x10", "1_0"]), 1).encode()
    if kind == "trailing comma":
        return text.replace("}", ",}", 1).encode()
    if kind == "duplicate":
        return text.replace('"dx refined": 0.4', '"dx refined": 0.4, "dx refined": 0.2').encode()
    if kind == "bom":
        return b"\xef\xbb\xbf" + text.encode()
    if kind == "bytes":
        i = rng.randrange(len(text))
        return text[:i].encode() + rng.choice([b"\xff", b"\xc3", b"\x00", b"\xed\xa0\x80"]) + \
            text[i:].encode()
    if kind == "empty":
        return rng.choice([b"", b" ", b"\n", b"null", b"{}"])
    i = rng.randrange(len(text))
    return (text[:i] + text[i + 1:]).encode()


def _stl_mutation(rng: random.Random) -> bytes:
    kind = rng.choice(["truncate", "flip", "empty", "ascii", "junk"])
    if kind == "truncate":
        return CUBE_STL[:rng.randrange(len(CUBE_STL))]
    if kind == "flip":
        data = bytearray(CUBE_STL)
        for _ in range(rng.randint(1, 20)):
            data[rng.randrange(len(data))] = rng.randrange(256)
        return bytes(data)
    if kind == "empty":
        return b""
    if kind == "ascii":
        return b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n" \
            b"vertex 0 1 0\nendloop\nendfacet\nendsolid x\n"
    return bytes(rng.randrange(256) for _ in range(rng.randint(0, 600)))


@dataclass
class Case:
    """One fuzzed input: the bytes of input_data.json and of cube.stl beside it."""

    text: bytes
    stl: bytes = CUBE_STL
    doc: Any = None  # the mutated document, when the text is its JSON dump
    what: str = ""


def mutate(rng: random.Random) -> Case:
    """The tutorial's input with 1 to 3 random mutations."""
    doc: Any = copy.deepcopy(TUTORIAL_DATA)
    stl = CUBE_STL
    r = rng.random()
    if r < 0.05:  # top level not an object
        doc = rng.choice([[doc], "input", 3, None, True, [], list(doc)])
        return Case(json.dumps(doc).encode(), doc=doc, what="top level")
    if r < 0.15:
        return Case(_text_mutation(rng, json.dumps(doc, indent=4)), what="text")
    if r < 0.2:
        stl = _stl_mutation(rng)
    names = []
    for _ in range(rng.choice([1, 1, 1, 2, 3])):
        if not isinstance(doc, dict):
            break
        m = rng.choice(TREE_MUTATIONS)
        names.append(getattr(m, "__name__", "replace"))
        doc = m(rng, doc)
    return Case(json.dumps(doc, indent=4).encode(), stl=stl, doc=doc, what=",".join(names))


# ------------------------------------------------------------------------------------------
# In process: load_config returns a config or raises InputError
# ------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def case_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz") / "a" / "b" / "case"


def _write(folder: Path, case: Case) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "cube.stl").write_bytes(case.stl)
    path = folder / "input_data.json"
    path.write_bytes(case.text)
    return path


def _check_loaded(config: dict) -> None:
    """What a returned config promises."""
    from mpmx.resources import available_memory, estimate_memory

    def walk(node: Any) -> None:
        if isinstance(node, dict):
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)
        elif isinstance(node, float):
            assert math.isfinite(node)
    walk({k: v for k, v in config.items() if not k.startswith("_")})
    assert 1 <= config["Solver"]["number of increments"] <= 1_000_000
    assert len(config["Material"]["layers"]) == config["Material"]["number of layers"] == 1
    available = available_memory()
    assert available is None or estimate_memory(config) <= available
    if config["Rigid body"] is not None:
        assert Path(config["Rigid body"]["geometry"]).is_file()


LOADS = {"config": 0, "InputError": 0}


@settings(max_examples=EXAMPLES, deadline=None, derandomize=not RANDOM, database=None,
          suppress_health_check=list(HealthCheck))
@given(rng=st.randoms(use_true_random=False))
def test_load_config_returns_a_config_or_raises_input_error(case_dir: Path,
                                                            rng: random.Random) -> None:
    case = mutate(rng)
    path = _write(case_dir, case)
    root = case_dir.parents[2]
    before = sorted(p.relative_to(root) for p in root.rglob("*"))
    try:
        config = load_config(path)
    except InputError as exc:
        message = str(exc)
        assert message.strip() and "Traceback" not in message
        assert all(line.strip() for line in message.splitlines()), message
        LOADS["InputError"] += 1
    else:
        _check_loaded(config)
        LOADS["config"] += 1
    # loading creates nothing, anywhere near the input file
    assert sorted(p.relative_to(root) for p in root.rglob("*")) == before


def test_fuzzing_reached_both_outcomes() -> None:
    """The in-process run above produced valid configs as well as errors (when it ran)."""
    if sum(LOADS.values()) == 0:
        pytest.skip("the fuzzing test did not run in this session")
    assert LOADS["config"] > 0 and LOADS["InputError"] > 0, LOADS


# ------------------------------------------------------------------------------------------
# Through the command line: exit 0, 2 or 3; no traceback; no hang
# ------------------------------------------------------------------------------------------

def _short_run(case: Case) -> Case:
    """At most 2 increments when that key stays valid, and outputs kept beside the input."""
    doc = case.doc
    if not isinstance(doc, dict):
        return case
    solver = doc.get("Solver")
    if isinstance(solver, dict):
        n = solver.get("number of increments")
        if isinstance(n, (int, float)) and not isinstance(n, bool) and math.isfinite(n) \
                and float(n).is_integer() and n >= 1:
            solver["number of increments"] = min(int(n), 2)
    output = doc.get("Output Data")
    if isinstance(output, dict):
        folder = output.get("output directory")
        if isinstance(folder, str) and (folder.startswith(("/", "~")) or ".." in folder):
            output["output directory"] = "output"
    return Case(json.dumps(doc, indent=4).encode(), stl=case.stl, doc=doc, what=case.what)


# chosen among the first 300 seeds so that the outcomes differ: exit 2 (0, 1), a run that
# finishes (7, 13), the GIMPs pushed out of the mesh: exit 3 (39)
CLI_SEEDS = [0, 1, 7, 13, 39]


@pytest.mark.parametrize("seed", CLI_SEEDS)
def test_fuzzed_input_through_the_command_line(tmp_path: Path, seed: int) -> None:
    case = _short_run(mutate(random.Random(seed)))
    path = _write(tmp_path / "case", case)
    t0 = time.perf_counter()
    result = subprocess.run([sys.executable, "-m", "mpmx", "run", str(path), "--quiet"],
                            cwd=tmp_path, capture_output=True, text=True, timeout=120)
    elapsed = time.perf_counter() - t0
    detail = f"seed {seed} ({case.what}), {elapsed:.1f} s:\n{result.stderr[-3000:]}"
    assert result.returncode in (0, 2, 3), detail
    assert "Traceback" not in result.stderr + result.stdout, detail
    if result.returncode == 2:
        assert result.stderr.startswith("mpmx: error: "), detail
        assert not (tmp_path / "case" / "output").exists(), detail
