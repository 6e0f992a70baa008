"""Every key of ``input_data.json`` in one table: type, default, range, unit, meaning.

The table :data:`SCHEMA` drives both the validation in :mod:`mpmx.config.loader` and the
reference page ``docs/input_format.md``, which :mod:`mpmx.config.input_page` generates::

    python -m mpmx.config.input_page > docs/input_format.md

Block and key names are those of the AMPSSIE input file, spelt exactly as there.
The key types (:class:`mpmx.config.key_types.Key` and its makers) are in :mod:`mpmx.config.key_types`.
"""
from __future__ import annotations

from mpmx.config.key_types import Key, Ref, _xyz, block, choice, integer, list_of, number, path, text

YES_NO = ("yes", "no")

#: The most load increments a run may ask for.
MAX_INCREMENTS = 1_000_000
#: Mesh coordinates may lie at most this many cells of ``dx refined`` from 0, so that every
#: node stays resolved in double precision (and cell counts stay countable).
MAX_CELLS_FROM_ZERO = 10**9
FACES = ("neg x-plane", "pos x-plane", "neg y-plane", "pos y-plane", "neg z-plane", "pos z-plane")

#: One rigid body: the ``"Rigid body"`` block, and each entry of ``"Rigid bodies"``.
RIGID_BODY = block("A rigid body pushed into the material.", {
    "geometry": path("STL file of the body's surface, looked up beside the input file, "
                     "then in the package's meshes folder.", suffix=".stl"),
    "name": text("Name of the body in the log and the output files; absent: the STL file's "
                 "name without `.stl` (a second body of the same name gets `_2`, ...).", None),
    "placement": choice("`on top`: the surface is translated vertically so that its lowest "
                        "point touches the top of the GIMP box (x and y as in the STL file, the "
                        "tutorial's rule); `as given`: the STL coordinates are used as they are.",
                        ("on top", "as given"), "on top"),
    **_xyz(lambda a: number(f"Total {a} displacement of the body over the run, applied in "
                            "equal increments (without `Stages`; with them, each stage gives "
                            "the body's displacement).", 0.0, unit="m"),
           "prescribed displacement"),
    **_xyz(lambda a: number(f"{a} component of the body's total rotation vector (axis times "
                            "angle) over the run, about its `centre of rotation`, applied in equal "
                            "increments about the same axis (without `Stages`; with them, each "
                            "stage gives the body's rotation).", 0.0, unit="rad"),
           "prescribed rotation"),
    **_xyz(lambda a: number(f"{a} velocity of the body in a dynamic run without `Stages` "
                            "(constant over the run, in place of `prescribed displacement`: "
                            "the displacement is the velocity times the run's duration); absent: the "
                            "displacement is given.",
                            None, unit="m/s"),
           "prescribed velocity"),
    **_xyz(lambda a: number(f"{a} component of the body's angular velocity vector in a dynamic "
                            "run without `Stages` (constant, about its `centre of rotation`, in "
                            "place of `prescribed rotation`); absent: the rotation is given.", None,
                            unit="rad/s"),
           "prescribed angular velocity"),
    **_xyz(lambda a: number(f"{a} coordinate of the point the body rotates about, in the STL "
                            "file's coordinates (moved with the surface by `placement`; it then "
                            "follows the body's displacement); absent: that coordinate of the "
                            "volume centroid of the surface.", None, unit="m"),
           "centre of rotation"),
    **{f"{a} dof": choice(f"The body's {a} translation (of its centre of rotation): "
                          "`prescribed` (by `prescribed displacement` or the stages), `fixed` "
                          "(none), or `free`: an unknown of the Newton solve, driven by the "
                          "contact force and the body's weight.", ("prescribed", "free", "fixed"),
                          "prescribed") for a in "xyz"},
    **{f"{a} rotation dof": choice(f"The body's rotation about {a} (about its centre of "
                                   "rotation): `prescribed` (by `prescribed rotation` or the "
                                   "stages), `fixed` or `free` (driven by the contact torque and "
                                   "the weight's moment).", ("prescribed", "free", "fixed"),
                                   "prescribed") for a in "xyz"},
    "mass": number("Mass of the body; its weight mass x `Solver` `gravity` (times the gravity "
                   "factor) acts at the volume centroid of the surface, on its free dofs.",
                   0.0, unit="kg", ge=0),
    "rotational inertia": number("AMPSSIE's name: one moment of inertia about every axis "
                                 "through the centre of rotation (a sphere, a cube); use "
                                 "`inertia x|y|z` for different principal moments. Read by "
                                 "dynamic stages only; absent: `inertia x|y|z`.", None,
                                 unit="kg m^2", ge=0),
    **_xyz(lambda a: number(f"Moment of inertia about the body-frame {a} axis through the "
                            "centre of rotation (the frame of the STL file; principal axes); "
                            "absent: `rotational inertia` (else 0). Read by dynamic stages "
                            "(inertia terms); static stages do not use it.", None,
                            unit="kg m^2", ge=0), "inertia"),
    "normal penalty factor": number("p_f in the contact stiffness of a GIMP corner (see "
                                    "`penalty scaling`): the ratio of the contact spring to the "
                                    "GIMP's own axial stiffness E (V_p0)^(1/3) by default.",
                                    50.0, gt=0),
    "penalty scaling": choice("How the penalty factors make a corner stiffness [N/m]. "
                              "`GIMP stiffness`: eps = p E (V_p0)^(2/3) / l_p0 with l_p0 = "
                              "(V_p0)^(1/3) the initial GIMP size, a stiffness in any unit system "
                              "whose factor means the same at every GIMP size. `tutorial`: eps = "
                              "p E (V_p0)^(2/3), the formula of the AMPSSIE tutorial, which is a "
                              "force, not a stiffness: the same input in mm gives a 1000x "
                              "stiffer contact than in m, and halving the GIMPs halves the "
                              "factor's effect (see docs/method.md, Contact).",
                              ("GIMP stiffness", "tutorial"), "GIMP stiffness"),
    "friction coefficient": number("Coulomb friction coefficient mu between the body and the "
                                   "GIMP corners (0: frictionless; a large value such as 10 "
                                   "makes a rough, no-slip interface).", 0.0, ge=0),
    "tangential penalty factor": number("p_T in the stick stiffness of a corner, scaled as the "
                                        "normal one (`penalty scaling`); absent: the normal "
                                        "penalty factor.", None, gt=0),
}, default=None)

#: Time stepping of dynamic stages (AMPSSIE's ``solve type``; the names of the other keys are
#: the issue's, not checked against AMPSSIE's code): in ``Solver`` and, overriding, per stage.
NEWMARK_KEYS: dict[str, Key] = {
    "dt": number("Time step of a `dynamic` stage (the largest: a stage of duration D runs "
                 "ceil(D / dt) equal steps). Needed by `dynamic` stages only; absent: each "
                 "`dynamic` stage gives its own.", None, unit="s", gt=0),
    "final time": number("Time at the end of a `dynamic` stage, counted from the start of the "
                         "run (`static` stages take no time). Needed by `dynamic` stages only; "
                         "absent: each `dynamic` stage gives its own.",
                         None, unit="s", gt=0),
    "beta": number("Newmark beta of `dynamic` stages: du = dt v + dt^2 ((1/2 - beta) a + beta "
                   "a_new). 1/4 with gamma 1/2 is the trapezoidal rule: no numerical damping. "
                   "Unconditional stability needs beta >= gamma / 2.", 0.25, gt=0, le=0.5),
    "gamma": number("Newmark gamma of `dynamic` stages: v_new = v + dt ((1 - gamma) a + gamma "
                    "a_new). Above 1/2 it damps high frequencies (with beta = (gamma + 1/2)^2 / "
                    "4 the most).", 0.5, ge=0.5, le=1),
    "contact integration": choice(
        "How a `dynamic` step integrates the rigid-body contact: its force acts as an impulse "
        "over the step (not carried in the accelerations), either `end of step` (the penalty "
        "force at the step's end, backward Euler: an impact never gains energy but loses part "
        "of its rebound; a contact that slides or rolls acts where the body is) or `energy "
        "conserving` (the discrete gradient of the penalty energy between the step's start and "
        "end: an impact keeps its energy, but on a curved body that slides or rolls the force "
        "acts about half a step behind, docs/method.md#dynamic-stages). Trapezoidal Newmark "
        "only (beta 1/4, gamma 1/2); with gamma > 1/2 the contact force is the step end's, "
        "carried in the accelerations.", ("end of step", "energy conserving"), "end of step"),
}

#: One entry of ``"Stages"``.
STAGE = block("One stage of the loading, ramped linearly over its increments from where the "
              "previous stage ended.", {
    "name": text("A label for the log.", ""),
    "solve type": choice("`static` or `dynamic` (see `Solver` `solve type`); absent: the "
                         "`Solver`'s.", ("static", "dynamic"), None),
    **{name: Key(k.kind, k.description.split(" Needed by")[0].rstrip(".") + "; absent: the `Solver`'s.", None,
                 k.unit, k.range) for name, k in NEWMARK_KEYS.items()},
    "adaptivity": choice("The octree's refinement during the stage, in a run whose `Mesh` "
                         "`adaptivity` is not `none`: `rigid body surface` (refined around the "
                         "bodies at every increment), `uniform` (every leaf at `dx refined`) or "
                         "`none` (the leaves stay as the previous stage left them: the base "
                         "cells in a first stage); absent: the `Mesh`'s.",
                         ("none", "uniform", "rigid body surface"), None),
    "refinement buffer": number("With `adaptivity` `rigid body surface`: the stage's refinement "
                                "buffer (see `Mesh`); absent: the `Mesh`'s.", None, unit="m", ge=0),
    "number of increments": integer("Load increments of the stage; absent: the `Solver` "
                                    "`number of increments`. Not in a `dynamic` stage, whose "
                                    "steps follow from `dt` and `final time`.", None, ge=1,
                                    le=MAX_INCREMENTS),
    "gravity factor": number("Multiple of `Solver` `gravity` reached at the end of the stage "
                             "(ramped from its value at the stage start); absent: that of the "
                             "previous stage (1 for the first).", None, ge=0),
    "traction factor": number("Multiple of `Solver` `traction` reached at the end of the stage; "
                              "absent: that of the previous stage (1 for the first).", None, ge=0),
    "rigid bodies": list_of("The displacement of each rigid body during the stage, in the order "
                            "of the bodies; bodies not listed stay where they are.",
                            block("One body's motion in the stage.", {
                                **_xyz(lambda a: number(f"{a} displacement of the body during "
                                                        "the stage.", 0.0, unit="m"),
                                       "displacement"),
                                **_xyz(lambda a: number(f"{a} component of the body's rotation "
                                                        "vector (axis times angle) during the "
                                                        "stage, about its centre of rotation, in "
                                                        "equal increments.", 0.0, unit="rad"),
                                       "rotation"),
                                **_xyz(lambda a: number(f"{a} velocity of the body during a "
                                                        "dynamic stage (constant; in place of "
                                                        "`displacement`, which is then the "
                                                        "velocity times the stage's duration); "
                                                        "absent: the displacement is given.",
                                                        None, unit="m/s"),
                                       "velocity"),
                                **_xyz(lambda a: number(f"{a} component of the body's angular "
                                                        "velocity vector during a dynamic stage "
                                                        "(constant; in place of `rotation`); "
                                                        "absent: the rotation is given.",
                                                        None, unit="rad/s"),
                                       "angular velocity"),
                            }), default=None),
})

# ------------------------------------------------------------------------------------------
# The schema: block -> key -> Key.
# ------------------------------------------------------------------------------------------
SCHEMA: dict[str, Key] = {
    "Mesh": block("The background mesh: a uniform grid of hexahedra, or an octree (`adaptivity`).", {
        **_xyz(lambda a: number(f"Edge length of the mesh box along {a}; a whole number of "
                                "`dx refined`.", unit="m", gt=0), "domain size"),
        "dx refined": number("Edge length of the (cubic) hexahedral cells (with `adaptivity`: "
                             "of the smallest, refined, leaves).", unit="m", gt=0),
        "adaptivity": choice("The background mesh. `none`: the uniform grid of `dx refined`. "
                             "`uniform`: an octree with every leaf at `dx refined` (the octree "
                             "path on a uniform mesh). `rigid body surface`: an octree of base "
                             "cells of `base element size`, whose leaves that a rigid body's "
                             "surface passes through (or within `refinement buffer` of it) are "
                             "refined to `dx refined` at every increment, 2:1 balanced across "
                             "faces and edges; hanging nodes are constrained to the coarse "
                             "leaf's field. GIMPs start at `GIMPs per element` per leaf edge; "
                             "one that enters a leaf smaller than `GIMPs per element` times "
                             "its width is split (never merged back). Runs under `mpirun` "
                             "(every rank builds the same tree).",
                             ("none", "uniform", "rigid body surface"), "none"),
        "base element size": number("With `adaptivity`: edge length of the base (largest) "
                                    "octree cells, `dx refined` times a power of 2 (at most "
                                    "2^10); absent: `dx refined` (no coarse cells).", None,
                                    unit="m", gt=0),
        "refinement buffer": number("With `adaptivity` `rigid body surface`: leaves within this "
                                    "distance of a body's surface are refined to `dx refined` "
                                    "too (e.g. 2 x `dx refined`).", 0.0, unit="m", ge=0),
        "refinement layers": integer("With `adaptivity` `rigid body surface`: a leaf within "
                                     "this many of its own widths of a body's surface (beyond "
                                     "`refinement buffer`) is split as well, so that each "
                                     "coarser level starts about this many of its cells away "
                                     "from the finer one: a graded mesh, its cells growing "
                                     "with the distance from the body (0: the finest leaves "
                                     "hug the surface and only the 2:1 balance grades the "
                                     "rest; 1 or 2 take the coarse cells' stiffening away from "
                                     "the contact, README).", 0, ge=0, le=8),
        **_xyz(lambda a: number(f"Minimum {a} corner of the mesh box.", 0.0, unit="m"),
               "domain origin"),
    }),
    "Initial GIMP distribution": block("The box filled with GIMPs at the start of the run.", {
        **_xyz(lambda a: number(f"Extent along {a} of the box filled with GIMPs; must lie "
                                "inside the mesh.", unit="m", gt=0),
               "Initial GIMP distribution"),
        **_xyz(lambda a: number(f"Minimum {a} corner of the box filled with GIMPs.",
                                Ref("Mesh", f"domain origin {a}"), unit="m"),
               "Initial GIMP distribution origin"),
        "GIMPs per element": integer("GIMPs per cell edge: 2 gives 2 x 2 x 2 GIMPs per cell.",
                                     2, ge=1, le=8),
        **_xyz(lambda a: number(f"Initial {a} velocity of every GIMP (a body thrown or "
                                "dropped); only with a `dynamic` first stage.", 0.0,
                                unit="m/s"), "initial velocity"),
    }),
    "Boundary conditions": block("Constraints on the faces of the mesh box and on whole "
                                 "displacement components. A face holds only where GIMPs reach "
                                 "it (the nodes no GIMP supports are fixed anyway); see the "
                                 "checks below.", {
        **{face: choice(f"`roller`: no {face[4]} displacement on the face at the "
                        f"{'minimum' if face[:3] == 'neg' else 'maximum'} {face[4]} of the mesh; "
                        "`fixed`: no displacement at all there (a clamp).",
                        ("roller", "fixed", "free"), "free") for face in FACES},
        **{f"{a} dof": choice(f"`fixed`: the {a} displacement of every node is zero.",
                              ("fixed", "free"), "free") for a in "xyz"},
    }, default={}),
    "Material": block("The materials, one layer each.", {
        "number of layers": integer("How many entries `layers` has.", ge=1),
        "layers": list_of("The material layers.", block("One material layer.", {
            "type": choice("Constitutive model: `Elastic` (or `Hencky`) is Hencky "
                           "hyperelasticity, `NeoHookean` compressible neo-Hookean "
                           "(psi = mu/2 (I1 - 3) - mu ln J + lambda/2 (ln J)^2), `VonMises` "
                           "Hencky elasticity with a perfectly plastic von Mises surface "
                           "(needs `yield stress`), `DruckerPrager` Hencky elasticity with a "
                           "Drucker-Prager cone and non-associated flow (`friction angle`, "
                           "`dilation angle`, `cohesion`).",
                           ("Elastic", "Hencky", "NeoHookean", "VonMises", "DruckerPrager")),
            "empirical data": text("A free label for the layer.", ""),
            "depth from": number("Top of the layer, as depth below the top of the GIMP box "
                                 "(horizontal layers, listed from the top).", 0.0, unit="m", ge=0),
            "depth to": number("Bottom of the layer, as depth below the top of the GIMP box; "
                               "the last layer's reaches to the bottom whatever is given.", 1e30,
                               unit="m", gt=0),
            "assigned material properties": block("The parameters of the model.", {
                "E": number("Young's modulus.", unit="Pa", gt=0),
                "nu": number("Poisson's ratio.", gt=-1, lt=0.5),
                "density": number("Mass density, for the weight under `gravity`.", 0.0,
                                  unit="kg/m^3", ge=0),
                "yield stress": number("von Mises yield stress q = sqrt(3 J2) of the Kirchhoff "
                                       "stress (`VonMises` only, where it must be > 0; sqrt(3) "
                                       "s_u for an undrained strength s_u).", 0.0, unit="Pa", ge=0),
                "friction angle": number("Drucker-Prager friction angle phi (cone matched to "
                                         "triaxial compression).", 30.0, unit="degree", gt=0, lt=90),
                "dilation angle": number("Drucker-Prager dilation angle psi, at most the friction "
                                         "angle (non-associated flow; psi = phi is associated).",
                                         0.0, unit="degree", ge=0, lt=90),
                "cohesion": number("Drucker-Prager cohesion c.", 0.0, unit="Pa", ge=0),
                "K0": number("Ratio of horizontal to vertical effective stress for `initial "
                             "stress` `K0`; absent: Jaky's 1 - sin(phi) for `DruckerPrager`, "
                             "nu / (1 - nu) for the other models. A K0 that puts a plastic layer "
                             "(`DruckerPrager`, `VonMises`) outside its yield surface is refused, "
                             "with the admissible range in the message.", None, gt=0),
            }),
        })),
    }),
    "Rigid body": RIGID_BODY,
    "Rigid bodies": list_of("Several rigid bodies, each a block as `Rigid body` (use one of the "
                            "two keys, not both).", RIGID_BODY, default=None),
    "Solver": block("The load stepping and the Newton-Raphson iterations.", {
        "solve type": choice("`static`: quasi-static load increments over a pseudo-time (no "
                             "inertia); `dynamic`: implicit Newmark time steps of `dt` up to "
                             "`final time`, with the GIMPs' inertia (consistent mass). With "
                             "`Stages`, the type of the stages that do not give their own.",
                             ("static", "dynamic")),
        **NEWMARK_KEYS,
        "load type": choice("Deprecated and ignored: what drives the problem is what the input "
                            "gives, together: `gravity`, `traction` and the rigid bodies' "
                            "displacements, all ramped with the pseudo-time. Accepted so that "
                            "AMPSSIE inputs still run: given, the run notes it; absent: nothing.",
                            ("rigid body displacement", "gravity", "traction"), None),
        **_xyz(lambda a: number(f"Gravitational acceleration along {a}, a dead load rho g "
                                "ramped with the pseudo-time.", 0.0, unit="m/s^2"), "gravity"),
        "traction plane": choice("Face of the body (its initial extreme on that side) loaded by "
                                 "the uniform traction below; `none`: no traction.",
                                 FACES + ("none",), "none"),
        **_xyz(lambda a: number(f"Uniform nominal traction along {a} on the `traction plane` face, "
                                "a dead load ramped with the pseudo-time.", 0.0, unit="Pa"),
               "traction"),
        "initial stress": choice("`K0`: the GIMPs start in the geostatic state of horizontally "
                                 "layered ground under the full gravity (sigma_zz = -integral "
                                 "of rho g from the top of the GIMP box, sigma_xx = sigma_yy = "
                                 "K0 sigma_zz per layer) and gravity is on from the start; "
                                 "`none`: stress free.", ("none", "K0"), "none"),
        "number of increments": integer("Load increments over the run (pseudo-time step "
                                        "1 / number); with `Stages`, of the static stages that "
                                        "do not give theirs; absent: allowed only when no "
                                        "static stage needs it (`dynamic` stages take their "
                                        "steps from `dt` and `final time`).", None,
                                        ge=1, le=MAX_INCREMENTS),
        "tolerance": number("Newton converges when |residual| / |reference force| falls "
                            "below this.", 1e-9, gt=0),
        "max iterations": integer("Newton iterations allowed per increment before it is cut.",
                                  20, ge=1, le=1000),
        "ghost factor": number("Ghost penalty: face stiffness factor * E * h / 3 on the faces of "
                               "cut cells (`ghost fill threshold`), acting on each increment; "
                               "0 switches it off (and sliver cells then stall Newton). 0.1 "
                               "keeps the Newton matrix conditioned for any fill fraction; "
                               "the cantilever and footing answers move by less than 0.6 % "
                               "(bench/ghost_factor.py, docs/method.md: Ghost penalty).", 0.1, ge=0),
        "ghost fill threshold": number("A cell is cut, and its faces carry the ghost penalty, "
                                       "when the GIMPs fill less than this fraction of it. Full "
                                       "cells read 0.99 to 1.01 once deformed (GIMP volumes "
                                       "J V0 do not tile the boxes exactly), and cells filled "
                                       "10 % or more keep the matrix conditioned on their own.",
                                       0.1, gt=0, le=1),
        "line search": choice("A backtracking line search takes the best of 1/2, 1/4, 1/8 of "
                              "a Newton correction that increases the error (or fails: "
                              "inverted GIMPs). `auto`: it starts within an increment once the "
                              "error has grown twice or a correction fails (a contact, slip or "
                              "plastic state switching back and forth makes plain Newton "
                              "cycle); `always`: from the first correction; `on retry`: only "
                              "when an increment is retried after plain Newton failed. In each "
                              "case an increment that fails is retried once with it on from "
                              "the start, then cut. `on retry` keeps the answers of the versions "
                              "before it, where contact has several equilibria within the "
                              "tolerance (docs/method.md); plastic flow or friction that makes "
                              "plain Newton cycle (examples/strip_footing) wants `always`.",
                              ("on retry", "auto", "always"), "on retry"),
        "predictor": choice("Where each increment's Newton iterations start. `extrapolate` (the "
                            "default): from the previous converged increment's nodal displacement "
                            "increment scaled by the ratio of the increments (within a stage; "
                            "the first increment of a stage starts from zero), taken only when "
                            "its residual is smaller than at zero (one more residual "
                            "evaluation per increment); an increment that fails from the "
                            "prediction, or wanders from it, is retried from zero. The issue's "
                            "icosphere (bench/newton_cost.py): 23 Newton iterations in 6 increments "
                            "instead of 36; frictional sliding and plastic collapse gain little. "
                            "Where contact has several equilibria within the tolerance (a faceted "
                            "body) it can reach another one than a start from zero (the spheres "
                            "of bench/newton_cost.py: 0.03-0.05 % apart; docs/performance.md). "
                            "`none`: from zero (mpmx before 25 Dec 2026).",
                            ("none", "extrapolate"), "extrapolate"),
        "first contact set": choice("Which GIMP corners are in contact at the first Newton "
                                    "iterate of an increment (at zero or at the predictor's "
                                    "start). `penetrating`: every corner inside a rigid body. "
                                    "`last converged`: only those in contact at the end of the "
                                    "last increment (the others join from the second "
                                    "iteration), instead of every corner the body overlaps "
                                    "once it has moved, most of which the next iterations "
                                    "release again (the issue's sphere, bench/sphere_newton.py: "
                                    "33 Newton iterations instead of 44, 29 with the predictor; "
                                    "it reached another of the faceted sphere's equilibria in "
                                    "the last increment, docs/performance.md).",
                                    ("penetrating", "last converged"), "penetrating"),
        "F-bar": choice("`yes`: the stress of each GIMP follows its deformation with the "
                        "volume change replaced by the mean of its cell (F-bar, Coombs et al. "
                        "2018), which removes the volumetric locking of isochoric plastic flow "
                        "(von Mises, undrained clay) and of nearly incompressible elasticity; "
                        "`no`: each GIMP's own deformation.", YES_NO, "no"),
        "linear solver": choice(
            "Linear solver for the Newton systems. `mumps`, `superlu_dist`, `petsc-lu`: every "
            "Newton matrix factorised (exact Newton steps). `mumps-reuse`, `superlu_dist-reuse`, "
            "`petsc-lu-reuse`: the factorisation of an earlier Newton matrix (of this increment "
            "or an earlier one) preconditions GMRES on the current one, and a new one is made "
            "when the Krylov iterations it costs add up to the price of a factorisation (with "
            "the symbolic analysis reused while the matrix pattern is that of the increment); "
            "the Newton steps are then inexact, each solved to an Eisenstat-Walker relative "
            "residual of at most 1e-4 and tight at the end, which converges to the state of "
            "exact steps (contact problems can have several equilibria within the tolerance: "
            "looser solves were seen to reach another one). `cg-gamg`: CG (GMRES for a "
            "non-symmetric tangent) with smoothed-aggregation AMG and the six rigid-body modes "
            "as near-null space, each matrix solved to 1e-12; `gamg-reuse`: that "
            "preconditioner kept across iterations and increments as the factorisations of "
            "`-reuse`. `cg-gmg`, `gmg-reuse`: the same two with geometric multigrid on the "
            "uniform background grid (trilinear interpolations to grids coarsened by 2, "
            "Galerkin coarse matrices, ILU(0) smoothing) in place of AMG, `cg-gmg` with a new "
            "set-up for each Newton matrix (numbers only within an increment) and each step "
            "solved to an Eisenstat-Walker residual of at most 1e-8, tight at the end; on an "
            "octree their AMG twins, with a note. `auto`: a direct solver (MUMPS if PETSc has it) on every "
            "matrix where a factorisation is predicted to take under 0.06 s (about 3,000 "
            "dofs), else the cheaper per Newton iteration of `mumps-reuse` and `cg-gmg` "
            "(`gamg-reuse` on an octree) by the cost model of `mpmx.solver_model` "
            "(measured on a 2-core machine: `cg-gmg` from about 3,500 dofs on the uniform grid, "
            "`mumps-reuse` on an octree). A "
            "direct solver is never given a problem "
            "whose factorisation does not fit in memory: the iterative path takes its place, "
            "with a note in the log.",
                                ("auto", "mumps", "superlu_dist", "petsc-lu", "mumps-reuse", "superlu_dist-reuse",
                                 "petsc-lu-reuse", "cg-gamg", "gamg-reuse", "cg-gmg", "gmg-reuse"), "auto"),
        "max increment cuts": integer("How many times a failing increment may be halved "
                                      "(the smallest increment is 1 / (number of increments "
                                      "x 2^cuts)).", 8, ge=0, le=40),
    }),
    "Stages": list_of("The loading in stages, run in order (e.g. gravity first, then the rigid "
                      "body pushed in). Absent: one stage of `Solver` `number of increments` "
                      "with gravity, traction and each body's `prescribed displacement` ramped "
                      "from 0 to their full value. Pseudo-time runs from k - 1 to k in stage k.",
                      STAGE, default=None),
    "Output Data": block("What is written, and where.", {
        "vtu data": choice("Write the GIMPs and the mesh as VTU files.", YES_NO, "yes"),
        "vtk data": choice("Write the rigid body as VTK files.", YES_NO, "yes"),
        "csv data": choice("Write `mpData_<n>.csv`, one row per GIMP (id, initial and current "
                           "position, displacement, Cauchy stress, elastic log strain, volume, "
                           "plastic strain, layer), with the VTU files.", YES_NO, "no"),
        "text data": choice("`contact cube` appends a row to cube_summary.csv.",
                            ("contact cube", "none"), "none"),
        "output directory": path("Folder for the results, relative to the input file's folder.",
                                 "output"),
        "output every": integer("Write VTU/VTK every N increments, and always the last.",
                                1, ge=1),
        "checkpoint every": integer("Write the whole state to `checkpoint_<n>/` every N "
                                    "increments (0: never); `mpmx run INPUT --restart "
                                    "output/checkpoint_<n>` continues from it.", 0, ge=0),
    }, default={}),
}

# Relative tolerance of the geometric consistency checks.
GEOMETRY_RTOL = 1e-9

# Checks that involve several keys; carried out in mpmx.config.loader.
CROSS_CHECKS: tuple[str, ...] = (
    "Each `Mesh` `domain size` is a whole number (at least 1) of `dx refined` "
    f"(relative tolerance {GEOMETRY_RTOL:g}).",
    f"Every mesh coordinate lies within {MAX_CELLS_FROM_ZERO:.0e} cells of `dx refined` from 0 "
    "(farther out, double precision cannot tell the nodes apart).",
    "The box filled with GIMPs (origin to origin + extent) lies inside the mesh box.",
    "Each `Initial GIMP distribution` extent is a whole number (at least 1: the box is not "
    "empty) of GIMP spacings `dx refined` / `GIMPs per element` "
    f"(relative tolerance {GEOMETRY_RTOL:g}).",
    "`Material` `number of layers` equals the number of entries in `layers`; with several "
    "layers their `depth from` / `depth to` ranges start at 0 and follow each other without gap "
    "or overlap. A GIMP belongs to the layer holding the depth of its centre.",
    "The `Rigid body` `geometry` file exists, is read by trimesh as an STL file, holds "
    "triangles with finite coordinates and is a closed (watertight) surface enclosing a "
    "volume.",
    "The `Output Data` `output directory` is a folder or can be made: neither it nor a "
    "folder above it is an existing file, and the nearest existing one is writable. Loading "
    "the input never creates it.",
    "A `DruckerPrager` layer's `dilation angle` is at most its `friction angle` (psi <= phi).",
    "With `Mesh` `adaptivity` other than `none`: `base element size` is `dx refined` times "
    "2^k (k = 0 to 10) and each `domain size` a whole number of it; the GIMP box starts a whole "
    "number of GIMP spacings from the mesh origin; `rigid body surface` "
    "needs a rigid body; `F-bar`, a `traction plane` and `checkpoint every` are not available "
    "on the octree yet (it runs under mpirun as on the uniform grid).",
    "A `roller` or `fixed` face that no GIMP reaches holds nothing: the run warns about it, and "
    "refuses it (before any output) when the other constraints then leave a rigid-body mode "
    "(translation or rotation of the whole body) free. A Newton matrix that is singular all the "
    "same (MUMPS null pivots, or a correction beyond the mesh) names the free mode: an input "
    "error (exit status 2) without rigid bodies; with them, a failed increment (contacts may "
    "hold the body at the next iterate).",
    "With `initial stress` `K0`, the K0 state of each `DruckerPrager` or `VonMises` layer lies "
    "inside its yield surface down to the layer's deepest GIMP (checked when the run starts, "
    "before any output).",
    "A `dynamic` stage (`solve type` of the stage, else of `Solver`) has a `dt` and a "
    "`final time` (its own or the `Solver`'s), a `final time` after the end of the previous "
    "dynamic stage (0 for the first), at most 1000000 steps, no `number of increments` of its "
    "own, beta >= gamma / 2 (unconditional stability), and every layer a `density` > 0. An "
    "`initial velocity` needs a dynamic first stage.",
    "File and folder names contain no NUL character, and a leading `~user` names a user "
    "that exists.",
    "The run fits in memory: the estimate of `mpmx.resources.estimate_memory` (see below) "
    "is at most the memory available (`MemAvailable` in `/proc/meminfo`). This check comes "
    "last, once every other check has passed.",
)
