"""Read ``input_data.json``, check it against the schema, fill the defaults, find the files.

:func:`load_config` returns a plain nested dict keyed exactly as the JSON file (block -> key ->
value) with every optional key filled in. Every problem in the file is collected and reported
in one :class:`~mpmx.errors.InputError`, one problem per line, each starting with its key path.
Loading never creates or touches the output folder.
"""
from __future__ import annotations

import difflib
import json
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Mapping

from mpmx.errors import InputError

if TYPE_CHECKING:
    from mpmx.config.key_types import Key

# mpmx.config.schema is imported inside the functions, not here: mpmx.config imports this
# module, and a schema already imported would make `python -m mpmx.config.schema` warn.

_INVALID: Any = object()  # stands in for a value that failed its check (already reported)


# ------------------------------------------------------------------------------------------
# Public API
# ------------------------------------------------------------------------------------------

def load_config(config: str | os.PathLike | Mapping[str, Any], *,
                base_dir: str | os.PathLike | None = None) -> dict[str, Any]:
    """Load and validate an input: the path of an ``input_data.json``, or a dict with the same
    blocks and keys (e.g. ``json.load`` of such a file, or a config loaded before).

    Relative file names (``"Rigid body"."geometry"``, ``"Output Data"."output directory"``)
    resolve against ``base_dir``: by default the file's folder for a path, the current folder
    for a dict (for a loaded config, its own ``"_input_dir"``). The dict is not modified.

    Returns the blocks as nested dicts with defaults filled (an absent ``"Rigid body"`` is
    ``None``), ``"Rigid body"."geometry"`` and ``"Output Data"."output directory"`` as absolute
    paths (str), ``"_derived"`` (the key paths filled from other keys: the tangential penalty
    factor, body names, GIMP box origin), and ``"_input_path"`` (absolute :class:`~pathlib.Path` of the file; ``None``
    for a dict) and ``"_input_dir"`` (the folder names were resolved against).
    Raises :class:`~mpmx.errors.InputError` listing every problem found, one per line, each
    starting with its key path: the same messages for a dict as for the file.
    """
    if isinstance(config, Mapping):
        data = _plain(config, loaded="_input_dir" in config)
        input_path = None
        default_dir = config.get("_input_dir") or os.getcwd()
        folder = Path(os.path.abspath(Path(base_dir if base_dir is not None else default_dir)
                                      .expanduser()))
        where = "input"
    else:
        input_path = Path(os.path.abspath(Path(config).expanduser()))
        data = _read_json(input_path)
        folder = Path(os.path.abspath(Path(base_dir).expanduser())) if base_dir is not None \
            else input_path.parent
        where = str(input_path)
    if not isinstance(data, dict):
        raise InputError(f"{where}: the top level must be a JSON object {{...}}, "
                         f"got {_show(data)}")
    checked = _validate(data, folder)
    checked["_input_path"] = input_path
    checked["_input_dir"] = folder
    from mpmx.resources import check_memory

    check_memory(checked)  # last: it needs every count checked
    return checked


def _validate(data: dict[str, Any], folder: Path) -> dict[str, Any]:
    """The checked config of the parsed input ``data``; names resolve against ``folder``."""
    from mpmx.config.checks import (_check_bodies_and_stages, _check_gimp_spacing,
                                    _check_gimps_inside_mesh, _check_layer_count,
                                    _check_layer_models, _check_mesh_cells, _check_octree)
    from mpmx.config.key_types import Key
    from mpmx.config.schema import SCHEMA

    errors: list[str] = []
    derived: list[str] = []
    config = _check_object(data, Key("object", "input file", fields=SCHEMA), "", errors)
    _resolve_refs(config, config, derived)
    _check_mesh_cells(config, errors)
    _check_gimps_inside_mesh(config, errors)
    _check_gimp_spacing(config, errors)
    _check_layer_count(config, errors)
    _resolve_paths(config, folder, errors)
    _check_bodies_and_stages(config, errors, derived)
    _check_layer_models(config, errors)
    from mpmx.config.timestepping import _check_time_stepping

    _check_time_stepping(config, errors)
    _check_octree(config, errors)
    if errors:
        raise InputError("\n".join(errors))
    config["_derived"] = derived
    return config


def _plain(value: Any, loaded: bool = False) -> Any:
    """A deep copy of a Python input as JSON would give it: dicts, lists, str, int, float,
    bool, None (tuples and numpy arrays become lists, numpy scalars Python numbers, Paths
    strings). ``loaded``: ``value`` is a config returned by :func:`load_config`, whose private
    ``"_..."`` keys and ``None`` values (absent optional keys and blocks) are left out."""
    if isinstance(value, Mapping):
        out = _JsonObject()
        for k, v in value.items():
            if loaded and (v is None or (isinstance(k, str) and k.startswith("_"))):
                continue
            out[k] = _plain(v, loaded)
        return out
    if isinstance(value, (list, tuple)):
        return [_plain(v, loaded) for v in value]
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        return _plain(value.tolist(), loaded)  # numpy arrays and scalars
    return value


def rigid_bodies(config: dict[str, Any]) -> list[dict[str, Any]]:
    """The rigid body blocks of a loaded config, from ``"Rigid body"`` or ``"Rigid bodies"``
    (empty when there is none)."""
    if config.get("Rigid bodies") is not None:
        return list(config["Rigid bodies"])
    return [config["Rigid body"]] if config.get("Rigid body") is not None else []


def deprecation_notes(config: dict[str, Any]) -> list[str]:
    """One line for each deprecated key given in a loaded config (keys that are accepted and
    ignored: ``"Solver"."load type"``, never read since the loads act together)."""
    load_type = config["Solver"].get("load type")
    if load_type is None:
        return []
    return [f"Solver.load type: '{load_type}' is deprecated and ignored (accepted for AMPSSIE "
            "inputs): mpmx applies every load the input gives (gravity, traction, the rigid "
            "bodies' displacements) together"]


def _body_keys(config: dict[str, Any]) -> list[tuple[str, Any]]:
    """(key path, block) of each rigid body as the user wrote it."""
    if isinstance(config.get("Rigid bodies"), list):
        return [(f"Rigid bodies[{i}]", b) for i, b in enumerate(config["Rigid bodies"])]
    return [("Rigid body", config.get("Rigid body"))] if config.get("Rigid body") is not None else []


def stage_moves(stages) -> list[tuple[int, int, dict[str, Any]]]:
    """(stage index, body index, entry) of every body entry of ``"Stages"`` (the list as the user
    wrote it; entries that are not objects are left to the schema's messages)."""
    out = []
    for k, stage in enumerate(stages if isinstance(stages, list) else []):
        moves = stage.get("rigid bodies") if isinstance(stage, dict) else None
        out.extend((k, j, mv) for j, mv in enumerate(moves if isinstance(moves, list) else [])
                   if isinstance(mv, dict))
    return out


def resolve_file(name: str | os.PathLike, input_dir: str | os.PathLike, *,
                 key: str = "file") -> Path:
    """Find the file ``name``: as is when absolute, else in ``input_dir``, then in the
    package's meshes folder. ``key`` names the input key in the error message.

    Raises :class:`~mpmx.errors.InputError` naming ``key`` and the places looked in.
    """
    try:
        found, message = _locate(name, Path(input_dir), key)
    except ValueError as exc:
        raise InputError(f"{key}: {exc}") from None
    if found is None:
        raise InputError(message)
    return found


def meshes_dir() -> Path:
    """The folder of the STL files shipped with mpmx (package ``mpmx.meshes``)."""
    import mpmx.meshes

    return Path(mpmx.meshes.__file__).parent


# ------------------------------------------------------------------------------------------
# Reading
# ------------------------------------------------------------------------------------------

class _JsonObject(dict):
    """A parsed JSON object that remembers the keys given more than once."""

    duplicates: tuple[str, ...] = ()


def _object_pairs(pairs: list[tuple[str, Any]]) -> _JsonObject:
    obj = _JsonObject(pairs)
    if len(obj) < len(pairs):
        seen: set[str] = set()
        obj.duplicates = tuple(dict.fromkeys(k for k, _ in pairs if k in seen or seen.add(k)))
    return obj


def _read_json(path: Path) -> Any:
    """Parse the file, turning every reading or syntax problem into an InputError."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(f"{path}: input file not found") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a folder, not an input file") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a UTF-8 text file ({exc.reason} at byte {exc.start})") \
            from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read the input file: {exc.strerror or exc}") from None
    try:
        return json.loads(text, object_pairs_hook=_object_pairs)
    except json.JSONDecodeError as exc:
        trailing_comma = exc.doc[:exc.pos].rstrip().endswith(",") and \
            exc.doc[exc.pos:exc.pos + 1] in ("}", "]")
        hint = " (a comma before the closing bracket?)" if trailing_comma else ""
        raise InputError(f"{path}: malformed JSON at line {exc.lineno}, column {exc.colno}: "
                         f"{exc.msg}{hint}") from None
    except RecursionError:
        raise InputError(f"{path}: malformed JSON: nested too deeply") from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise InputError(f"{path}: malformed JSON: {exc}") from None


# ------------------------------------------------------------------------------------------
# Checking one value against its Key
# ------------------------------------------------------------------------------------------

def _join(where: str, name: str) -> str:
    return f"{where}.{name}" if where else name


def _show(value: Any) -> str:
    """A value as the user wrote it in JSON, shortened."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, float) and not math.isfinite(value):
        return "NaN" if math.isnan(value) else ("Infinity" if value > 0 else "-Infinity")
    if isinstance(value, dict):
        return "an object {...}"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _check(value: Any, key: Key, where: str, errors: list[str]) -> Any:
    """The checked, normalised value, or _INVALID after recording the problem in ``errors``."""
    if key.kind == "object":
        return _check_object(value, key, where, errors)
    if key.kind == "list":
        return _check_list(value, key, where, errors)
    try:
        return _check_scalar(value, key)
    except ValueError as exc:
        errors.append(f"{where}: {exc}")
        return _INVALID


def _check_scalar(value: Any, key: Key) -> Any:
    """Normalise a number, integer or string; ValueError with the message when bad."""
    from mpmx.config.key_types import describe_type

    bad = ValueError(f"expected {describe_type(key)}, got {_show(value)}")
    if key.kind in ("number", "integer"):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        try:
            x = float(value)
        except OverflowError:
            raise bad from None
        if not math.isfinite(x) or (key.kind == "integer" and not x.is_integer()):
            raise bad
        result: int | float = int(value) if key.kind == "integer" else x
        if key.range is not None and not key.range.contains(result):
            raise bad
        return result
    if not isinstance(value, str):
        raise bad
    if key.kind == "choice" and value not in key.choices:
        hint = _suggest(value, key.choices)  # the choices are in ``bad`` already
        raise ValueError(f"{bad}{hint if hint.startswith(';') else ''}")
    if key.kind == "path":
        if not value.strip() or not value.lower().endswith(key.suffix.lower()):
            raise bad
        if "\0" in value:
            raise ValueError(f"{_show(value)} contains a NUL character")
    return value


def _check_object(value: Any, key: Key, where: str, errors: list[str]) -> Any:
    """Check an object's keys (unknown, duplicate, missing) and each value; fill defaults."""
    if not isinstance(value, dict):
        errors.append(f"{where}: expected an object {{...}}, got {_show(value)}")
        return _INVALID
    noun = "block" if not where else "key"
    for name in getattr(value, "duplicates", ()):
        errors.append(f"{_join(where, name)}: {noun} given more than once")
    checked: dict[str, Any] = {}
    for name, sub_value in value.items():
        if name in key.fields:
            checked[name] = _check(sub_value, key.fields[name], _join(where, name), errors)
        else:
            errors.append(f"{_join(where, name)}: unknown {noun}{_suggest(name, key.fields)}")
    for name, sub in key.fields.items():
        if name in checked:
            continue
        if sub.required:
            errors.append(f"{_join(where, name)}: required {noun} is missing")
        else:
            checked[name] = _default(sub, _join(where, name), errors)
    return {name: checked[name] for name in key.fields if name in checked}


def _check_list(value: Any, key: Key, where: str, errors: list[str]) -> Any:
    if not isinstance(value, list) or not value:
        errors.append(f"{where}: expected a non-empty list [...], got {_show(value)}")
        return _INVALID
    return [_check(item, key.item, f"{where}[{i}]", errors) for i, item in enumerate(value)]


def _default(key: Key, where: str, errors: list[str]) -> Any:
    """The default of an absent optional key; an object default ``{}`` is filled in full."""
    if key.kind == "object" and key.default is not None:
        return _check_object(dict(key.default), key, where, errors)
    return key.default


def _suggest(name: str, known: Iterable[str]) -> str:
    """``; did you mean 'x'?`` for the closest known name (case-insensitive), else the list."""
    by_lower = {k.lower(): k for k in known}
    close = difflib.get_close_matches(name.lower(), list(by_lower), n=1, cutoff=0.6)
    if close:
        return f"; did you mean '{by_lower[close[0]]}'?"
    return " (expected one of " + ", ".join(f"'{k}'" for k in by_lower.values()) + ")"


def _resolve_refs(node: Any, root: dict[str, Any], derived: list[str] | None = None,
                  where: str = "") -> None:
    """Replace defaults that point at another key (:class:`Ref`) by that key's value; their
    key paths go to ``derived``."""
    from mpmx.config.key_types import Ref

    if not isinstance(node, dict):
        return
    for name, value in node.items():
        if isinstance(value, Ref):
            target = root.get(value.block)
            node[name] = target.get(value.key, _INVALID) if isinstance(target, dict) else _INVALID
            if derived is not None:
                derived.append(_join(where, name))
        else:
            _resolve_refs(value, root, derived, _join(where, name))


# ------------------------------------------------------------------------------------------
# Checks across keys
# ------------------------------------------------------------------------------------------

def _block(config: dict[str, Any], name: str) -> dict[str, Any]:
    value = config.get(name)
    return value if isinstance(value, dict) else {}


def _valid(*values: Any) -> bool:
    return all(v is not _INVALID and v is not None for v in values)


def stl_problem(path: str | os.PathLike) -> str | None:
    """Why the STL file ``path`` cannot be a rigid body, or None when it is a closed surface.

    Reads it as :meth:`mpmx.contact.rigid.RigidBody.from_stl` does (trimesh, vertices merged).
    """
    import numpy as np
    import trimesh  # lazily: loading an input without a rigid body needs no trimesh

    try:
        with np.errstate(all="ignore"):
            surface = trimesh.load(str(path), force="mesh", file_type="stl")
    except Exception as exc:  # trimesh raises many kinds
        return f"cannot read STL file {path}: {type(exc).__name__}: {exc}"
    if not isinstance(surface, trimesh.Trimesh) or len(surface.faces) == 0:
        return f"{path} holds no triangles (an empty or unreadable STL file)"
    if not np.all(np.isfinite(surface.vertices)):
        return f"{path} has vertex coordinates that are NaN or infinite"
    with np.errstate(all="ignore"):
        surface.merge_vertices()
        if not surface.is_watertight:
            return f"{path} is not a closed surface (not watertight): the rigid body must " \
                   "enclose a volume"
        size = float(np.max(surface.extents))
        volume = abs(float(surface.volume))
    if not (math.isfinite(volume) and volume > 1e-9 * size**3):
        return f"{path} encloses no volume (a flat or degenerate surface)"
    return None


# ------------------------------------------------------------------------------------------
# Files and folders
# ------------------------------------------------------------------------------------------

def _expand(name: str | os.PathLike) -> Path:
    """``name`` with ``~`` expanded; ValueError for a NUL character or an unknown ``~user``."""
    if "\0" in os.fspath(name):
        raise ValueError(f"{_show(os.fspath(name))} contains a NUL character")
    try:
        return Path(name).expanduser()
    except RuntimeError as exc:  # ~user that does not exist, or no home folder
        raise ValueError(f"cannot expand '~' in {_show(os.fspath(name))}: {exc}") from None


def _is_file(path: Path) -> bool:
    """Path.is_file that also says False for a name the file system refuses (too long,
    not encodable)."""
    try:
        return path.is_file()
    except (OSError, ValueError):
        return False


def _locate(name: str | os.PathLike, input_dir: Path, key: str) -> tuple[Path | None, str]:
    """The file found (or None) and the message to give when it is not.

    Raises ValueError for a name that cannot be a file name (see :func:`_expand`).
    """
    wanted = _expand(name)
    if wanted.is_absolute():
        candidates = [wanted]
    else:
        candidates = [input_dir / wanted, meshes_dir() / wanted]
    for candidate in candidates:
        if _is_file(candidate):
            return Path(os.path.abspath(candidate)), ""
    shown = _shorten(os.fspath(name))
    if wanted.is_absolute():
        return None, f"{key}: file '{shown}' not found"
    return None, (f"{key}: file '{shown}' not found in the input file's folder {input_dir} "
                  f"nor in the mpmx meshes folder {meshes_dir()}")


def _shorten(name: str, limit: int = 120) -> str:
    """A long file name cut in the middle, for messages."""
    return name if len(name) <= limit else f"{name[:limit - 30]}...{name[-25:]}"


def _folder_problem(folder: Path) -> str | None:
    """Why ``folder`` cannot be used (or made) as the output folder, or None. Touches nothing."""
    try:
        if folder.exists():
            if not folder.is_dir():
                return f"'{folder}' exists and is not a folder"
            if not os.access(folder, os.W_OK | os.X_OK):
                return f"cannot write in the folder '{folder}' (no permission)"
            return None
        for parent in folder.parents:
            if parent.exists():
                if not parent.is_dir():
                    return f"cannot make the folder '{folder}': '{parent}' is a file"
                if not os.access(parent, os.W_OK | os.X_OK):
                    return f"cannot make the folder '{folder}': no permission to write in " \
                           f"'{parent}'"
                return None
    except (OSError, ValueError) as exc:
        return f"'{folder}' cannot be a folder: {getattr(exc, 'strerror', None) or exc}"
    return None


def _resolve_paths(config: dict[str, Any], input_dir: Path, errors: list[str]) -> None:
    """Rigid body geometry -> absolute file path of a closed STL surface; output directory ->
    absolute folder path that is or can be made a folder."""
    for where, rigid in _body_keys(config):
        if not (isinstance(rigid, dict) and _valid(rigid.get("geometry"))):
            continue
        try:
            found, message = _locate(rigid["geometry"], input_dir, f"{where}.geometry")
        except ValueError as exc:
            found, message = None, f"{where}.geometry: {exc}"
        if found is None:
            errors.append(message)
        else:
            rigid["geometry"] = str(found)
            problem = stl_problem(found)
            if problem:
                errors.append(f"{where}.geometry: {problem}")
    output = _block(config, "Output Data")
    if _valid(output.get("output directory")):
        try:
            folder = Path(os.path.normpath(input_dir / _expand(output["output directory"])))
        except ValueError as exc:
            errors.append(f"Output Data.output directory: {exc}")
            return
        problem = _folder_problem(folder)
        if problem:
            errors.append(f"Output Data.output directory: {problem}")
        output["output directory"] = str(folder)
