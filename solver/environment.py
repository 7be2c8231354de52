"""Load MPI the way the dolfinx wheel needs: `dolfinx_solver` (if installed) before dolfinx.

Import this module before any dolfinx/petsc4py import (notes/dolfinx-0.11.md). Users of
a conda-forge / Docker / Spack dolfinx have no `dolfinx_solver`; mpi4py comes first then.
PETSc is told to leave the signals alone (``-no_signal_handler``): its handler catches
SIGTERM and calls MPI_Abort, where granflow ends a run cleanly (``solver.faults``).
"""

try:
    import dolfinx_solver  # noqa: F401
except ImportError:
    pass
from mpi4py import MPI  # noqa: F401,E402

try:
    import petsc4py
except ImportError:
    pass
else:
    petsc4py.init(["granflow", "-no_signal_handler"])
