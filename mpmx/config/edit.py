"""Change, list and write back inputs from Python, without knowing the config's internals.

``replace(config, "Rigid body.normal penalty factor", 100)``  a re-validated copy, one key changed
``keys()``                                                     every key: path, type, default, text
``write_config(config, "input_data.json")``                   the JSON file that reproduces it

A key path joins the block and key names with ``.`` and list entries with ``[i]``, as the
:class:`~mpmx.errors.InputError` messages do: ``"Material.layers[0].assigned material
properties.E"``.
"""
from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from mpmx.config.loader import _body_keys, _plain, load_config, meshes_dir
from mpmx.errors import InputError

_PART = re.compile(r"^(?P<name>[^\[\]]+)(?P<index>(\[\d+\])*)$")


@dataclass(frozen=True)
class KeyInfo:
    """One key of the input, from the schema (:data:`mpmx.config.schema.SCHEMA`).

    ``path``: key path, ``[]`` standing for any entry of a list (``"Material.layers[].type"``);
    ``type``: the expected value in words (``"a number > 0"``); ``default``: the value taken when
    the key is absent (``None``: required, or no default; see ``required``); ``unit`` (may be
    empty); ``description``.
    """

    path: str
    type: str
    required: bool
    default: Any
    unit: str
    description: str


def keys() -> list[KeyInfo]:
    """Every key of the input file, blocks and nested keys in schema order."""
    from mpmx.config.schema import SCHEMA

    out: list[KeyInfo] = []
    for name, key in SCHEMA.items():
        _walk(name, key, out)
    return out


def _walk(path: str, key: Any, out: list[KeyInfo]) -> None:
    from mpmx.config.key_types import REQUIRED, Ref, describe_type

    default = key.default
    if default is REQUIRED:
        default = None
    elif isinstance(default, Ref):
        default = f"= {default.block}.{default.key}"
    out.append(KeyInfo(path, describe_type(key), key.required, default, key.unit,
                       key.description))
    for name, sub in key.fields.items():
        _walk(f"{path}.{name}", sub, out)
    if key.kind == "list" and key.item is not None:
        for name, sub in key.item.fields.items():
            _walk(f"{path}[].{name}", sub, out)


def _split(key_path: str) -> list[str | int]:
    """``"Material.layers[0].type"`` -> ``["Material", "layers", 0, "type"]``."""
    parts: list[str | int] = []
    for part in key_path.split("."):
        m = _PART.match(part)
        if not m:
            raise InputError(f"{key_path}: not a key path (block.key, list entries as [i])")
        parts.append(m["name"])
        parts += [int(i) for i in re.findall(r"\[(\d+)\]", m["index"])]
    return parts


def raw_input(config: Mapping[str, Any]) -> dict[str, Any]:
    """The input as a JSON file would hold it: a deep copy; for a loaded config without the
    private ``"_..."`` keys, the ``None`` of absent optional keys and the values filled from
    other keys (``"_derived"``: e.g. the tangential penalty factor, which then follows a changed
    normal one again)."""
    data = _plain(config, loaded="_input_dir" in config)
    for key_path in config.get("_derived", ()) if "_input_dir" in config else ():
        *parents, last = _split(key_path)
        node: Any = data
        for part in parents:
            node = node[part]
        node.pop(last, None)
    return data


def replace(config: Mapping[str, Any], key_path: str, value: Any, *,
            base_dir: str | os.PathLike | None = None) -> dict[str, Any]:
    """A copy of ``config`` with the key at ``key_path`` set to ``value``, validated again
    (:func:`~mpmx.config.load_config`); ``config`` is not changed.

    ``config``: a loaded config or an input dict. Missing blocks on the way are created
    (``replace(c, "Rigid body.normal penalty factor", 50)`` on an input without ``"Rigid
    body"`` then reports its missing required keys). Relative names resolve against
    ``base_dir`` (default: the loaded config's folder, else the current folder).
    Raises :class:`~mpmx.errors.InputError` naming the key path when the new value is bad.
    """
    data = raw_input(config)
    parts = _split(key_path)
    node: Any = data
    for i, part in enumerate(parts[:-1]):
        nxt = parts[i + 1]
        if isinstance(part, int):
            if not (isinstance(node, list) and part < len(node)):
                raise InputError(f"{key_path}: there is no entry {part} in that list")
        elif isinstance(node, dict) and node.get(part) is None:
            node[part] = [] if isinstance(nxt, int) else {}
        node = node[part]
    last = parts[-1]
    if isinstance(last, int) and not (isinstance(node, list) and last < len(node)):
        raise InputError(f"{key_path}: there is no entry {last} in that list")
    node[last] = _plain(value)
    folder = base_dir if base_dir is not None else config.get("_input_dir")
    return load_config(data, base_dir=folder)


def _portable(name: str, folder: Path) -> str:
    """An absolute file name written relative to ``folder`` when inside it, as a bare name when
    it is a shipped mesh that ``folder`` does not shadow, else as it is."""
    path = Path(name)
    if not path.is_absolute():
        return name
    try:
        return path.relative_to(folder).as_posix()
    except ValueError:
        pass
    if path.parent == meshes_dir() and not (folder / path.name).exists():
        return path.name
    return name


def write_config(config: Mapping[str, Any], path: str | os.PathLike) -> Path:
    """Write ``config`` (loaded or an input dict) as the ``input_data.json`` at ``path`` that
    reproduces its run: every key explicit (defaults filled), file and folder names relative
    to the file's folder where they are inside it (shipped meshes by name), else absolute.

    The config is validated first (relative names against its ``"_input_dir"``, else the
    current folder). Returns the absolute path written.
    """
    loaded = config if "_input_dir" in config else load_config(config)
    target = Path(os.path.abspath(Path(path).expanduser()))
    folder = target.parent
    data = raw_input(loaded)
    for where, body in _body_keys(data):
        if isinstance(body, dict) and isinstance(body.get("geometry"), str):
            body["geometry"] = _portable(body["geometry"], folder)
    out = data.get("Output Data")
    if isinstance(out, dict) and isinstance(out.get("output directory"), str):
        rel = _portable(out["output directory"], folder)
        out["output directory"] = rel if rel != "" else "."
    folder.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(data, indent=4) + "\n", encoding="utf-8")
    return target
