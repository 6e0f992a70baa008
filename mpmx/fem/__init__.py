"""The only package that imports dolfinx: background mesh, dof tables, boundary dofs, compiled
forms, PETSc matrices and linear solvers. A newer dolfinx is a change here and nowhere else."""
from mpmx.fem.background import Background, LinearSolver, block_matrix, to_scipy  # noqa: F401
