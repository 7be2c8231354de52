"""granflow meshes: built-in geometries (chute, silo, hopper) and user .msh files.

Every function returns a :class:`DomainMesh` (dolfinx mesh, facet tags, boundary
name -> tag map); gmsh runs on rank 0 only and the mesh is distributed over ``comm``.
"""

from .builders import chute, hopper, hopper_transition_height, silo
from .domain import BOUNDARY_IDS, DomainMesh, with_axis
from .msh import from_msh
from .session import gmsh_model

__all__ = [
    "BOUNDARY_IDS",
    "DomainMesh",
    "chute",
    "from_msh",
    "gmsh_model",
    "hopper",
    "hopper_transition_height",
    "silo",
    "with_axis",
]
