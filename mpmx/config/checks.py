"""Checks of the input that involve several keys (run by :func:`mpmx.config.load_config`
after each key was checked alone): the mesh is a whole number of cells, the GIMP box lies in
it and is a whole number of GIMP spacings, the layers, the rigid bodies and stages, the models.

Each check appends its problems, each starting with its key path, to ``errors``; values that
already failed (``_INVALID``) are skipped.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from mpmx.config.loader import _INVALID, _block, _body_keys, _show, _valid, stage_moves


def _check_mesh_cells(config: dict[str, Any], errors: list[str]) -> None:
    """Each domain size must be a whole number (>= 1) of cells of ``dx refined``, and every
    coordinate within MAX_CELLS_FROM_ZERO cells of 0."""
    from mpmx.config.schema import GEOMETRY_RTOL, MAX_CELLS_FROM_ZERO

    mesh = _block(config, "Mesh")
    dx = mesh.get("dx refined")
    for a in "xyz":
        size, lo = mesh.get(f"domain size {a}"), mesh.get(f"domain origin {a}")
        if not _valid(dx, size):
            continue
        cells = size / dx
        reach = max(abs(lo), abs(lo + size)) / dx if _valid(lo) else cells
        if not (math.isfinite(reach) and reach <= MAX_CELLS_FROM_ZERO):
            name = "domain origin" if _valid(lo) and abs(lo) / dx > MAX_CELLS_FROM_ZERO \
                else "domain size"
            errors.append(f"Mesh.{name} {a}: the mesh reaches {reach:.3g} cells of "
                          f"'dx refined' = {dx:.10g} from 0 in {a}, more than "
                          f"{MAX_CELLS_FROM_ZERO:.0e}: its nodes cannot be resolved")
            continue
        if round(cells) < 1 or abs(cells - round(cells)) > GEOMETRY_RTOL * cells:
            errors.append(f"Mesh.domain size {a}: {size:.10g} is not a whole number of cells "
                          f"of 'dx refined' = {dx:.10g} ({cells:.10g} cells)")


def _check_gimps_inside_mesh(config: dict[str, Any], errors: list[str]) -> None:
    """The box filled with GIMPs must lie inside the mesh box."""
    from mpmx.config.schema import GEOMETRY_RTOL

    mesh, gimps = _block(config, "Mesh"), _block(config, "Initial GIMP distribution")
    where = "Initial GIMP distribution.Initial GIMP distribution"
    for a in "xyz":
        lo, size = mesh.get(f"domain origin {a}"), mesh.get(f"domain size {a}")
        start, extent = gimps.get(f"Initial GIMP distribution origin {a}"), \
            gimps.get(f"Initial GIMP distribution {a}")
        if not _valid(lo, size, start, extent):
            continue
        hi, end = lo + size, start + extent
        tol = GEOMETRY_RTOL * max(size, abs(lo), abs(hi))
        span = f"the mesh spans [{lo:.10g}, {hi:.10g}] in {a}"
        if start < lo - tol:
            errors.append(f"{where} origin {a}: the GIMPs start at {start:.10g}, outside the "
                          f"mesh: {span}")
        if end > hi + tol:
            errors.append(f"{where} {a}: the GIMPs span [{start:.10g}, {end:.10g}], beyond the "
                          f"mesh: {span}")


def _check_gimp_spacing(config: dict[str, Any], errors: list[str]) -> None:
    """Each GIMP extent must be a whole number (>= 1) of GIMP spacings."""
    from mpmx.config.schema import GEOMETRY_RTOL

    dx = _block(config, "Mesh").get("dx refined")
    gimps = _block(config, "Initial GIMP distribution")
    per = gimps.get("GIMPs per element")
    if not _valid(dx, per):
        return
    spacing = dx / per
    where = "Initial GIMP distribution.Initial GIMP distribution"
    what = f"GIMP spacing 'dx refined' / 'GIMPs per element' = {spacing:.10g}"
    for a in "xyz":
        extent = gimps.get(f"Initial GIMP distribution {a}")
        if not _valid(extent):
            continue
        count = extent / spacing if spacing > 0 else math.inf  # a denormal dx / 2 is 0
        if not math.isfinite(count):
            errors.append(f"{where} {a}: {extent:.10g} is too many GIMP spacings ({what})")
        elif round(count) < 1:
            errors.append(f"{where} {a}: the GIMP box is empty: {extent:.10g} is less than one "
                          f"{what}")
        elif abs(count - round(count)) > GEOMETRY_RTOL * count:
            errors.append(f"{where} {a}: {extent:.10g} is not a whole number of GIMP spacings: "
                          f"{what} ({count:.10g} spacings)")


def _check_layer_count(config: dict[str, Any], errors: list[str]) -> None:
    material = _block(config, "Material")
    count, layers = material.get("number of layers"), material.get("layers")
    if _valid(count, layers) and count != len(layers):
        errors.append(f"Material.number of layers: {count}, but 'layers' has {len(layers)} "
                      f"entr{'y' if len(layers) == 1 else 'ies'}")
    elif _valid(layers) and len(layers) > 1:
        # horizontal layers: depth ranges below the top of the GIMP box, ordered, no gap or overlap
        try:
            ranges = [(float(lay["depth from"]), float(lay["depth to"])) for lay in layers]
        except (TypeError, KeyError, ValueError):
            return  # already reported
        for i, (a, b) in enumerate(ranges):
            if not b > a:
                errors.append(f"Material.layers[{i}].depth to: {b:g} m must be below 'depth from' "
                              f"({a:g} m)")
        if ranges[0][0] != 0.0:
            errors.append(f"Material.layers[0].depth from: the first layer starts at the top "
                          f"(0 m), got {ranges[0][0]:g} m")
        for i in range(1, len(ranges)):
            if abs(ranges[i][0] - ranges[i - 1][1]) > 1e-9 * max(1.0, abs(ranges[i][0])):
                errors.append(f"Material.layers[{i}].depth from: {ranges[i][0]:g} m, but the layer "
                              f"above ends at {ranges[i - 1][1]:g} m (layers must follow each "
                              "other without gap or overlap)")


def _check_bodies_and_stages(config: dict[str, Any], errors: list[str],
                             derived: list[str] | None = None) -> None:
    """One of "Rigid body" / "Rigid bodies"; unique names; with Stages, bodies move per stage;
    the K0 initial stress needs gravity along -z and Hencky-based layers."""
    if config.get("Rigid body") is not None and config.get("Rigid bodies") is not None:
        errors.append("Rigid bodies: give either 'Rigid body' (one body) or 'Rigid bodies' "
                      "(a list), not both")
        return
    bodies = _body_keys(config)
    seen: dict[str, int] = {}
    for where, rigid in bodies:
        if not isinstance(rigid, dict):
            continue
        if rigid.get("name") is None and _valid(rigid.get("geometry")):
            stem = Path(str(rigid["geometry"])).stem
            count = seen.get(stem, 0) + 1
            rigid["name"] = stem if count == 1 else f"{stem}_{count}"
            if derived is not None:
                derived.append(f"{where}.name")
        name = rigid.get("name")
        if isinstance(name, str):
            if not name.strip() or any(c in name for c in '/\\\0'):
                errors.append(f"{where}.name: {_show(name)} cannot name output files (empty, or "
                              "a '/' in it)")
            elif name in seen and rigid is not None:
                errors.append(f"{where}.name: {_show(name)} is the name of another rigid body")
            seen[name] = seen.get(name, 0) + 1
        if rigid.get("tangential penalty factor") is None and \
                _valid(rigid.get("normal penalty factor")):
            rigid["tangential penalty factor"] = rigid["normal penalty factor"]
            if derived is not None:
                derived.append(f"{where}.tangential penalty factor")
    stages = config.get("Stages")
    if isinstance(stages, list):
        for where, rigid in bodies:
            if not isinstance(rigid, dict):
                continue
            for a in "xyz":
                if rigid.get(f"prescribed displacement {a}") not in (0.0, None, _INVALID):
                    errors.append(f"{where}.prescribed displacement {a}: with 'Stages' each "
                                  "stage gives the bodies' displacement ('Stages[k].rigid "
                                  "bodies'); leave this out")
                if rigid.get(f"prescribed rotation {a}") not in (0.0, None, _INVALID):
                    errors.append(f"{where}.prescribed rotation {a}: with 'Stages' each "
                                  "stage gives the bodies' rotation ('Stages[k].rigid "
                                  "bodies'); leave this out")
                for key in (f"prescribed velocity {a}", f"prescribed angular velocity {a}"):
                    if rigid.get(key) not in (None, _INVALID):
                        errors.append(f"{where}.{key}: with 'Stages' each stage gives the "
                                      "bodies' motion ('Stages[k].rigid bodies', `velocity` in "
                                      "a dynamic stage); leave this out")
        for k, stage in enumerate(stages):
            moves = stage.get("rigid bodies") if isinstance(stage, dict) else None
            if isinstance(moves, list) and len(moves) > len(bodies):
                errors.append(f"Stages[{k}].rigid bodies: {len(moves)} entries, but there "
                              f"{'is' if len(bodies) == 1 else 'are'} {len(bodies)} rigid "
                              f"bod{'y' if len(bodies) == 1 else 'ies'}")
    _check_body_dofs(bodies, stages if isinstance(stages, list) else [], errors)
    solver = _block(config, "Solver")
    if solver.get("initial stress") == "K0":
        g = [solver.get(f"gravity {a}") for a in "xyz"]
        if _valid(*g) and not (g[0] == 0.0 and g[1] == 0.0 and g[2] < 0.0):
            errors.append("Solver.initial stress: 'K0' needs gravity along -z ('gravity x' = "
                          f"'gravity y' = 0, 'gravity z' < 0), got ({g[0]:g}, {g[1]:g}, {g[2]:g})")
        layers = _block(config, "Material").get("layers")
        if isinstance(layers, list):
            for i, lay in enumerate(layers):
                if isinstance(lay, dict) and lay.get("type") == "NeoHookean":
                    errors.append(f"Material.layers[{i}].type: 'K0' initial stress needs a "
                                  "Hencky-based model (Elastic, VonMises, DruckerPrager), "
                                  "not NeoHookean")


def _check_layer_models(config: dict[str, Any], errors: list[str]) -> None:
    """A Drucker-Prager layer dilates at most as much as its friction allows: psi <= phi."""
    layers = _block(config, "Material").get("layers")
    if not isinstance(layers, list):
        return
    for i, lay in enumerate(layers):
        if not (isinstance(lay, dict) and lay.get("type") == "DruckerPrager"):
            continue
        props = lay.get("assigned material properties")
        phi, psi = (props.get("friction angle"), props.get("dilation angle")) \
            if isinstance(props, dict) else (None, None)
        if _valid(phi, psi) and psi > phi:
            errors.append(f"Material.layers[{i}].assigned material properties.dilation angle: "
                          f"{psi:g} degrees is above the friction angle ({phi:g} degrees); "
                          "expected at most the friction angle (psi = phi: associated flow)")


def _check_body_dofs(bodies: list, stages: list, errors: list[str]) -> None:
    """A `free` or `fixed` body dof takes no prescribed motion, in the body block or a stage."""
    for j, (where, rigid) in enumerate(bodies):
        if not isinstance(rigid, dict):
            continue
        if rigid.get("rotational inertia") is not None and any(
                rigid.get(f"inertia {a}") is not None for a in "xyz"):
            errors.append(f"{where}.rotational inertia: give either 'rotational inertia' (one "
                          "moment for every axis) or 'inertia x|y|z', not both")
        for a in "xyz":
            # each dof's motion keys: in the body block, and in a stage's entry for the body
            for dof, keys, stage_keys in (
                    (f"{a} dof", (f"prescribed displacement {a}", f"prescribed velocity {a}"),
                     (f"displacement {a}", f"velocity {a}")),
                    (f"{a} rotation dof", (f"prescribed rotation {a}", f"prescribed angular velocity {a}"),
                     (f"rotation {a}", f"angular velocity {a}"))):
                status = rigid.get(dof, "prescribed")
                if status not in ("free", "fixed"):
                    continue
                for key in keys:
                    if rigid.get(key) not in (0.0, None, _INVALID):
                        errors.append(f"{where}.{key}: the {dof} is '{status}', so it takes no "
                                      "prescribed motion; leave this out or make it 'prescribed'")
                for k, jj, move in stage_moves(stages):
                    for sk in stage_keys:
                        if jj == j and move.get(sk) not in (0.0, None, _INVALID):
                            errors.append(f"Stages[{k}].rigid bodies[{j}].{sk}: the body's "
                                          f"{dof} is '{status}', so it takes no prescribed motion")


def _check_octree(config: dict[str, Any], errors: list[str]) -> None:
    """With an octree (``Mesh.adaptivity``): the base cell is dx refined x 2^k (k <= 10) and
    tiles the domain; a body for ``rigid body surface``; no F-bar, traction or checkpoints."""
    from mpmx.config.schema import GEOMETRY_RTOL

    mesh = _block(config, "Mesh")
    kind = mesh.get("adaptivity", "none")
    stages = config.get("Stages")
    staged = [(k, st.get("adaptivity")) for k, st in enumerate(stages if isinstance(stages, list) else [])
              if isinstance(st, dict) and st.get("adaptivity") not in (None, _INVALID)]
    if kind == "none":
        for k, own in staged:
            if own != "none":
                errors.append(f"Stages[{k}].adaptivity: {own!r} refines an octree, and the mesh is "
                              "the uniform grid (Mesh.adaptivity 'none'); give Mesh.adaptivity "
                              "(and 'base element size'), and 'none' to the stages that keep "
                              "their leaves")
    if kind in ("none", _INVALID):
        return
    if any(own == "rigid body surface" for _, own in staged) and not _body_keys(config):
        errors.append("Stages.adaptivity: 'rigid body surface' refines around a rigid body, and "
                      "the input has none ('Rigid body' or 'Rigid bodies')")
    dx, base = mesh.get("dx refined"), mesh.get("base element size")
    if _valid(dx, base) and base is not None:
        k = math.log2(base / dx)
        if not (-GEOMETRY_RTOL < k < 10 + 1e-9) or abs(base / dx - 2 ** round(k)) > GEOMETRY_RTOL * base / dx:
            errors.append(f"Mesh.base element size: {base:.10g} is not 'dx refined' = {dx:.10g} "
                          "times 1, 2, 4, ..., or 1024")
        else:
            for a in "xyz":
                size = mesh.get(f"domain size {a}")
                if _valid(size):
                    cells = size / base
                    if round(cells) < 1 or abs(cells - round(cells)) > GEOMETRY_RTOL * cells:
                        errors.append(f"Mesh.domain size {a}: {size:.10g} is not a whole number of "
                                      f"'base element size' = {base:.10g} ({cells:.10g} cells)")
    gimps = _block(config, "Initial GIMP distribution")
    if _valid(dx) and isinstance(gimps.get("GIMPs per element"), int):
        spacing = dx / gimps["GIMPs per element"]
        for a in "xyz":
            lo, start = mesh.get(f"domain origin {a}"), gimps.get(f"Initial GIMP distribution origin {a}")
            if _valid(lo, start):
                steps = (start - lo) / spacing
                if abs(steps - round(steps)) > GEOMETRY_RTOL * max(1.0, abs(steps)):
                    errors.append(f"Initial GIMP distribution.Initial GIMP distribution origin {a}: "
                                  f"with an octree (Mesh.adaptivity {kind!r}) the GIMP box starts a "
                                  f"whole number of GIMP spacings ({spacing:.10g}) from the mesh "
                                  f"origin; {start:.10g} is {steps:.10g} spacings from {lo:.10g}")
    if kind == "rigid body surface" and not _body_keys(config):
        errors.append("Mesh.adaptivity: 'rigid body surface' refines around a rigid body, and the "
                      "input has none ('Rigid body' or 'Rigid bodies')")
    solver = _block(config, "Solver")
    if solver.get("F-bar", "no") == "yes":
        errors.append("Solver.F-bar: not available on the octree mesh yet (Mesh.adaptivity "
                      f"{kind!r}); use 'no' or 'adaptivity': 'none'")
