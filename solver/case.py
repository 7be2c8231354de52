"""Case files: YAML validated by a pydantic schema (SI units, documented defaults).

``load_case(path)`` returns a validated ``Case`` or raises ``CaseError`` whose
``problems`` are one line each, ``"<file>: <key.path>: <what is wrong>"``. Physical
impossibilities (``physical_checks``) are errors; doubtful but solvable settings are
returned as warnings. ``docs/case-file.md`` is generated from this schema
(``python -m solver.docs``), so every key's unit and default is written once, here.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from solver.rheology import (
    POULIQUEN_F,
    POULIQUEN_F_INVERSE,
    POULIQUEN_G,
    Rheology,
    RheologyError,
    compile_expression,
)

Positive = Annotated[float, Field(gt=0)]


def _field(default: Any = ..., description: str = "", unit: str = "-", **kw: Any) -> Any:
    return Field(default, description=description, json_schema_extra={"unit": unit}, **kw)


class _Strict(BaseModel):
    """Unknown keys and non-finite numbers (.inf, .nan, also inside lists and mappings) are
    errors: no key of a case means anything at infinity."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class RheologyModel(_Strict):
    """F(phi), G(phi) of the mixing-length model (paper eqs. eta2, EoS, hyps)."""

    model: Literal["pouliquen", "custom"] = _field(
        "pouliquen", "`pouliquen`: F = phit, G = mu_s + (mu_2-mu_s)/(I0/phit+1) (paper eq. hyps); "
        "`custom`: your own F, G, F_inverse expressions")
    mu_s_deg: float | None = _field(None, "static friction angle; give this or `mu_s` "
                                    "(default 20.9, Jop et al.)", "deg", gt=0, lt=90)
    mu_s: float | None = _field(None, "static friction coefficient (tan of `mu_s_deg`)", gt=0)
    mu_2_deg: float | None = _field(None, "limiting friction angle at large I; give this or `mu_2` "
                                    "(default 32.76, Jop et al.)", "deg", gt=0, lt=90)
    mu_2: float | None = _field(None, "limiting friction coefficient", gt=0)
    I0: float = _field(0.279, "inertial-number scale of the mu(I) law", gt=0)
    phi_max: float = _field(0.6, "solid fraction of the jammed state (F = 0)", gt=0, le=1)
    phi_min: float = _field(0.5, "solid fraction at phit = 1 (I = 1 for pouliquen)", ge=0, lt=1)
    F: str | None = _field(None, "custom only: inertial number F(phi), an expression in phi, phit "
                           "and the parameters (see docs)")
    G: str | None = _field(None, "custom only: friction coefficient G(phi), an expression in phi, "
                           "phit and the parameters")
    F_inverse: str | None = _field(None, "custom only: phi as a function of I (the inverse of F), "
                                   "used by the 2D solver to eliminate phi")

    @model_validator(mode="after")
    def _consistent(self) -> RheologyModel:
        for name in ("mu_s", "mu_2"):
            if getattr(self, name) is not None and getattr(self, name + "_deg") is not None:
                raise ValueError(f"{name}: give either {name} or {name}_deg, not both")
        if self.phi_min >= self.phi_max:
            raise ValueError(
                f"phi_min: must be smaller than phi_max ({self.phi_max}), got {self.phi_min}")
        if self.coefficient("mu_2") <= self.coefficient("mu_s"):
            raise ValueError(f"mu_2: must exceed mu_s ({self.coefficient('mu_s'):.6g}), got "
                             f"{self.coefficient('mu_2'):.6g}")
        custom = {"F": self.F, "G": self.G, "F_inverse": self.F_inverse}
        if self.model == "pouliquen" and any(v is not None for v in custom.values()):
            raise ValueError("model: F, G, F_inverse are only read with model: custom")
        if self.model == "custom":
            missing = [k for k in ("F", "G") if custom[k] is None]
            if missing:
                raise ValueError(f"{missing[0]}: required with model: custom")
            for key, source in custom.items():
                if source is not None:
                    try:
                        names = ("I",) if key == "F_inverse" else ("phi", "phit")
                        compile_expression(source, names)
                    except RheologyError as err:
                        raise ValueError(f"{key}: {err}") from None
        return self

    def coefficient(self, name: Literal["mu_s", "mu_2"]) -> float:
        """mu_s or mu_2 as a coefficient, from whichever key the case gave."""
        defaults = {"mu_s": 20.9, "mu_2": 32.76}
        value = getattr(self, name)
        if value is not None:
            return value
        degrees = getattr(self, name + "_deg")
        return math.tan(math.radians(defaults[name] if degrees is None else degrees))

    def build(self) -> Rheology:
        """The ``Rheology`` used by the references and the forms."""
        sources = {"F_source": POULIQUEN_F, "G_source": POULIQUEN_G,
                   "F_inverse_source": POULIQUEN_F_INVERSE}
        if self.model == "custom":
            sources = {"F_source": self.F, "G_source": self.G, "F_inverse_source": self.F_inverse}
        return Rheology(mu_s=self.coefficient("mu_s"), mu_2=self.coefficient("mu_2"), I0=self.I0,
                        phi_max=self.phi_max, phi_min=self.phi_min, **sources)


class Material(_Strict):
    grain_diameter: Positive = _field(1.0e-3, "grain diameter d", "m")
    grain_density: Positive = _field(2500.0, "grain (material) density rho_p", "kg/m^3")
    rheology: RheologyModel = _field(RheologyModel(), "constitutive functions")


_AXISYMMETRIC = ("; in the (r, z) half plane: x is the radius r >= 0, y the height z, the "
                 "axis x = 0 a boundary of its own (u_r = 0); mass flow rates in kg/s for the "
                 "whole circle (needs symmetry: true, gravity along the axis)")


class _BuiltInGeometry(_Strict):
    """A chute, silo or hopper: an axisymmetric one is always the half plane."""

    @model_validator(mode="after")
    def _half_plane(self) -> _BuiltInGeometry:
        if self.axisymmetric and not self.symmetry:
            raise ValueError("symmetry: an axisymmetric case is solved in the (r, z) half plane "
                             "0 <= r <= width/2; symmetry: false has no meaning there")
        return self


class ChuteGeometry(_BuiltInGeometry):
    kind: Literal["chute"]
    width: Positive = _field(..., "chute width W = 2b; walls at x = +-W/2 (axisymmetric: the "
                             "pipe's diameter, wall at r = W/2)", "m")
    length: Positive = _field(..., "chute length; 0 <= y <= length", "m")
    fully_developed: bool = _field(True, "both ends carry one common unknown normal traction fixed "
                                   "by flow.mass_flow_rate (solution invariant along the chute); "
                                   "false: loaded top (top.surcharge), flow-rate-controlled outlet")
    symmetry: bool = _field(
        True, "solve the half domain 0 <= x <= W/2 with a symmetry line at x = 0")
    axisymmetric: bool = _field(False, "a vertical pipe of diameter W" + _AXISYMMETRIC)


class SiloGeometry(_BuiltInGeometry):
    kind: Literal["silo"]
    width: Positive = _field(..., "silo width W; side walls at x = +-W/2 (axisymmetric: "
                             "diameter)", "m")
    height: Positive = _field(..., "fill height H; floor at y = 0", "m")
    orifice_width: Positive = _field(..., "central orifice width D, |x| <= D/2 at y = 0 "
                                     "(axisymmetric: a round orifice of diameter D)", "m")
    symmetry: bool = _field(True, "solve the half domain 0 <= x <= W/2")
    axisymmetric: bool = _field(False, "a round silo of diameter W" + _AXISYMMETRIC)

    @model_validator(mode="after")
    def _orifice_fits(self) -> SiloGeometry:
        if self.orifice_width >= self.width:
            raise ValueError(f"orifice_width: must be smaller than width ({self.width}), "
                             f"got {self.orifice_width}")
        return self


class HopperGeometry(_BuiltInGeometry):
    kind: Literal["hopper"]
    width: Positive = _field(..., "bin width above the converging part (axisymmetric: the "
                             "cylinder's diameter)", "m")
    height: Positive = _field(..., "total height, outlet at y = 0", "m")
    outlet_width: Positive = _field(..., "outlet width D centred on x = 0 (axisymmetric: a "
                                    "round outlet of diameter D)", "m")
    half_angle_deg: float = _field(..., "wall half-angle from the vertical", "deg", gt=0, lt=90)
    symmetry: bool = _field(True, "solve the half domain 0 <= x <= width/2")
    axisymmetric: bool = _field(False, "a conical hopper (a cone of half-angle half_angle_deg "
                                "under a cylinder)" + _AXISYMMETRIC)

    @model_validator(mode="after")
    def _fits(self) -> HopperGeometry:
        if self.outlet_width >= self.width:
            raise ValueError(f"outlet_width: must be smaller than width ({self.width}), "
                             f"got {self.outlet_width}")
        rise = 0.5 * (self.width - self.outlet_width) / math.tan(math.radians(self.half_angle_deg))
        if rise >= self.height:
            raise ValueError(f"half_angle_deg: the converging walls rise {rise:.4g} m, "
                             f"more than height ({self.height}); lower half_angle_deg "
                             "or raise height")
        return self


class MshGeometry(_Strict):
    kind: Literal["msh"]
    file: Path = _field(..., "gmsh .msh file (relative to the case file)")
    boundaries: dict[Literal["wall", "inlet", "outlet", "symmetry", "floor", "orifice", "top",
                             "axis"],
                     list[str]] = _field(..., "granflow boundary name -> the file's physical-group "
                                         "names that form it")
    axisymmetric: bool = _field(False, "the file is a mesh of the (r, z) half plane x = r >= 0 "
                                "(y = z); its r = 0 boundary is `axis` (u_r = 0), not "
                                "`symmetry`; mass flow rates in kg/s for the whole circle "
                                "(needs gravity along the axis)")

    @model_validator(mode="after")
    def _axis_named(self) -> MshGeometry:
        if self.axisymmetric and "symmetry" in self.boundaries:
            raise ValueError("boundaries: an axisymmetric mesh has no symmetry line: name its "
                             "r = 0 boundary `axis`")
        if not self.axisymmetric and "axis" in self.boundaries:
            raise ValueError("boundaries: `axis` is the r = 0 boundary of an axisymmetric mesh; "
                             "set geometry.axisymmetric: true or name it `symmetry`")
        return self


Geometry = Annotated[ChuteGeometry | SiloGeometry | HopperGeometry | MshGeometry,
                     Field(discriminator="kind")]


class Wall(_Strict):
    """A Coulomb wall (friction_angle_deg) or a no-slip wall (no_slip: true)."""

    friction_angle_deg: float | None = _field(None, "Coulomb wall friction angle delta: "
                                              "|tau_w| = tan(delta) sigma_n (paper eq. culomb)",
                                              "deg", gt=0, lt=90)
    no_slip: bool = _field(False, "u = 0 on the wall instead of Coulomb slip")

    @model_validator(mode="after")
    def _one_kind(self) -> Wall:
        if self.no_slip == (self.friction_angle_deg is not None):
            raise ValueError(
                "friction_angle_deg: give exactly one of friction_angle_deg or no_slip: true")
        return self

    @property
    def tan_delta(self) -> float | None:
        return None if self.no_slip else math.tan(math.radians(self.friction_angle_deg))


class Top(_Strict):
    surcharge: float = _field(0.0, "normal stress on the top (inflow allowed); 0 = free surface",
                              "Pa", ge=0)
    pressure_imposed: bool = _field(
        False, "silos and hoppers: impose p = surcharge on the top and inlet (Dirichlet) "
        "instead of the traction alone (weakly); converges wide orifices under a free top "
        "next to Coulomb walls, but stalls more no-slip cases and moves the rate with the "
        "outlet floor (docs/decisions/orifice.md, \"The free top\")")
    inflow_density: Literal["at_rest", "interior"] = _field(
        "at_rest", "silos and hoppers: density of the grains fed through the top and inlet: "
        "`at_rest` rho_p phi_max (material at rest, I = 0: upwind data of the mass equation), "
        "`interior` the state's own density there, which dilates where p -> 0 and the walls "
        "shear the top layer; a free top over a wide orifice then stalls "
        "(docs/decisions/orifice.md, \"The free top's inflow density\")")


class Flow(_Strict):
    mass_flow_rate: float = _field(..., "imposed mass flow rate Mdot, per metre of depth, whole "
                                   "width (chutes only); axisymmetric: kg/s, whole circle",
                                   "kg/(m s)", ge=0)


MAX_CELLS = 500_000
"""Default ``mesh.max_cells`` (see its description; ``solver.resources`` has the figures)."""


class Mesh(_Strict):
    cell_size: Positive = _field(1.0e-3, "bulk cell size", "m")
    wall_cell_size: Positive = _field(2.5e-4, "cell size at walls (and orifice edges)", "m")
    structured: bool = _field(True, "chutes: structured triangles (graded across, uniform along "
                              "the chute); false: unstructured gmsh triangles")
    refinement_width: Positive | None = _field(
        None, "chutes: distance from the wall meshed at wall_cell_size (default: the 1D shear "
        "band plus a margin, at most W/2)", "m")
    align_to_yield_line: bool = _field(True, "fully developed chutes: put a mesh line where the "
                                       "1D solution yields (the velocity profile's kink)")
    max_cells: int = _field(
        MAX_CELLS, "bound on the mesh's cells, estimated from the sizes before meshing (a .msh "
        "file's are counted); above it the case is invalid. The default needs about 12 GB "
        "(P2/P1: 4.7 unknowns per cell, 5.3 kB per unknown with MUMPS): half of a 24 GB "
        "machine, room for a second rank's overhead", ge=1)

    @model_validator(mode="after")
    def _sizes(self) -> Mesh:
        if self.wall_cell_size > self.cell_size:
            raise ValueError(f"wall_cell_size: must not exceed cell_size ({self.cell_size}), "
                             f"got {self.wall_cell_size}")
        return self


class Regularization(_Strict):
    """Final regularization (solver.forms); continuation walks down to it."""

    shear_rate_eps: Positive = _field(1.0e-6, "final eps of |gamma_dot|_eps = sqrt(2 D:D + eps^2), "
                                      "in units of sqrt(g/d); the jammed core creeps at ~eps")
    slip_eps: Positive = _field(1.0e-5, "final eps_u of the slip direction u_t/sqrt(|u_t|^2 + "
                                "eps_u^2), in units of sqrt(g d)")
    pressure_floor: Positive = _field(1.0e-2, "p_floor of the smooth floor p_+ = (p + sqrt(p^2 + "
                                      "p_floor^2))/2 used where sqrt(p) and p G appear, in units "
                                      "of rho_p g d (raised at free outlets, `outlet_floor`, "
                                      "at their edges, `edge_floor`, and next to free tops, "
                                      "`top_floor`)")
    outlet_floor: Positive = _field(
        1.0, "at a free outlet (silo orifice, hopper outlet) the pressure floor is at least this "
        "times rho_b g h, h the outlet's cell size: the pressure over about one cell, over "
        "which the floor spreads the dilation at p -> 0; it vanishes with h "
        "(docs/decisions/orifice.md)")
    top_floor: Annotated[float, Field(ge=0)] = _field(
        1.0, "next to a free top (a silo's or hopper's) the pressure floor is at least this "
        "times rho_b g h_top exp(-distance / h_top), h_top the top's mean cell size: the "
        "outlet's rule on the top's cells, where an unloaded top meets a no-slip wall and "
        "its layer at the wall goes into tension; 0: no raised floor "
        "(docs/decisions/orifice.md, \"The free top's floor\")")
    edge_floor: Annotated[float, Field(ge=0)] = _field(
        5.0, "at a free outlet's edges with the `floor` boundary (a silo's orifice; not a "
        "hopper's converging walls) the pressure floor is at least this times rho_b g l "
        "exp(-distance / l), l = `edge_floor_length`: the pressure jumps there from the "
        "outlet's 0 to the floor's load within one cell of any size, and the orifice's "
        "opening can stall in that cell; the layer spreads the jump of p_+ over a "
        "grain-sized length. With `shear_rate_resolution` it converges the silo matrix's "
        "cells that either alone tips; 0: no raised floor (docs/decisions/orifice.md, \"The "
        "edge floor and the cell term together\", \"The edge floor at the floor only\")")
    edge_floor_length: Positive = _field(
        1.0, "l of `edge_floor`, in grain diameters")
    shear_rate_resolution: Annotated[float, Field(ge=0)] = _field(
        0.125, "scenes with a free outlet (silo, hopper, .msh): kappa_h of the cell term in "
        "|gamma_dot|_eps^2 = 2 D:D + (kappa_h h)^2 2 grad D : grad D + eps^2, h the cell's "
        "diameter: it keeps the viscosity's peak where the shear rate crosses zero inside a "
        "cell (the edge of a creeping zone) resolved as eps falls, and changes a smooth "
        "flow's |gamma_dot|^2 by O(h^2); with `edge_floor` it converges eps walks that fail "
        "near eps_hat 1e-3 at a stagnant zone's edge; 0: off; chutes never use it "
        "(docs/decisions/shear-rate-resolution.md)")
    inertial_number_cap: Positive = _field(
        3.0, "I_max of the smooth cap I / (1 + (I/I_max)^8)^(1/8) on the inertial number fed to "
        "F^-1: where p vanishes (a free outlet) I grows without bound and phi(I) would turn "
        "negative; the cap keeps phi >= F^-1(I_max) (pouliquen: phi_max - I_max (phi_max - "
        "phi_min)), which must be positive, and changes dense flow (I ~ 0.1) by (I/I_max)^8 / 8, "
        "below 1e-9. At 1.5 and 2 a hopper's outlet edge has more than one discrete solution, "
        "which the opening's path chooses between; from 3 the rate is unique and falls slowly "
        "with the cap (docs/decisions/inertial-number-cap.md)")


class Continuation(_Strict):
    """Log-linear walk of (shear_rate_eps, slip_eps) from `start` to their final values."""

    start: Positive = _field(1.0e-2, "first shear_rate_eps and slip_eps (units as above); "
                             "a failed first solve backs off to larger eps")
    step_decades: Positive = _field(0.5, "first and largest continuation step, in decades of eps")
    min_step_decades: Positive = _field(1.0 / 32, "smallest step tried after failed steps before "
                                        "giving up")
    max_stages: int = _field(40, "bound on continuation stages (failed ones included)", ge=1,
                             le=10_000)
    grow: float = _field(2.0, "factor on the step after an easy stage", gt=1)
    shrink: float = _field(0.5, "factor on the step after a failed stage", gt=0, lt=1)
    easy_iterations: int = _field(6, "a stage with at most this many Newton iterations is easy",
                                  ge=1, le=10_000)
    backoff_decades: Positive = _field(1.0, "if the very first stage fails, start this many "
                                       "decades of eps higher")
    max_backoff_decades: float = _field(2.0, "at most this many decades above `start`", ge=0)
    predictor: bool = _field(True, "start each stage from the secant extrapolation (linear in "
                             "eps) of the last two converged states")
    warm_start_decades: float = _field(
        2.0, "sweeps: each run keeps its converged state this many decades of eps above the "
        "end; the next run (same geometry and mesh) starts there and walks only the rest; if "
        "that fails, its own guess and the whole walk", ge=0)


class Newton(_Strict):
    """Each stage: PETSc SNES newtonls with a line search, LU by MUMPS."""

    max_iterations: int = _field(25, "Newton iterations per continuation stage", ge=1, le=10_000)
    rtol: Positive = _field(1.0e-12, "relative (dimensionless) residual tolerance")
    atol: Positive = _field(1.0e-9, "absolute (dimensionless) residual tolerance")
    step_tolerance: Positive = _field(1.0e-7, "converged when no unknown changes by more than "
                                      "this times its scale (sqrt(g d), rho_p g d); the residual "
                                      "has a round-off floor growing like 1/eps")
    linesearch: Literal["bt", "l2", "basic"] = _field("bt", "PETSc SNES line search")
    linearization: Literal["primal", "primal_dual"] = _field(
        "primal", "Jacobian of the viscous stress: `primal` (exact derivative of p_+ G 2D/"
        "|gamma_dot|_eps) or `primal_dual` (the stress direction as a dual variable projected "
        "onto its unit ball after each step; solver/dual.py)")
    intermediate_step_tolerance: Positive = _field(
        1.0e-4, "step_tolerance of the continuation stages before the last")
    floor_tolerance: Positive = _field(
        1.0e-5, "converged when the residual no longer drops 5x per iteration (its round-off "
        "floor) and no unknown changes by more than this times its scale")
    step_test_residual: Positive = _field(
        1.0e-4, "the step tests apply only below this dimensionless residual")
    min_lambda: Positive = _field(1.0e-6, "smallest line-search step, relative to the Newton step")
    stagnation_window: int = _field(
        0, "0: only max_iterations ends a stage; n > 0: from iteration 2n on, a stage also ends "
        "as failed once its residual, still above step_test_residual, fell by less than 2x "
        "over the last n iterations (the continuation then shortens its step): fewer "
        "iterations where the walk's stages converge quickly, failures of some scenes that "
        "converge without it (docs/decisions/newton-stagnation.md)", ge=0, le=10_000)
    mumps_workspace_percent: int = _field(100, "MUMPS workspace increase (ICNTL(14))", ge=0,
                                          le=100_000)
    direct_max_iterations: int = _field(
        10, "iterations allowed at the final eps from an accurate guess (the regularised 1D "
        "chute needs 5) before the continuation takes over", ge=1, le=10_000)


class LoadContinuation(_Strict):
    """Walk of a load from an easy start to the case's (developing chute: the top's surcharge
    from the 1D pressure; silo/hopper: the orifice's stress from the Janssen pressure)."""

    first_step: Positive = _field(0.25, "first step in t (the load's fraction of the way)")
    max_step: Positive = _field(0.5, "largest step in t")
    min_step: Positive = _field(1.0 / 256, "smallest step in t before giving up")
    max_stages: int = _field(60, "bound on the stages of the load walk", ge=1, le=10_000)
    opening_eps_hat: Positive = _field(
        0.1, "silos and hoppers: eps_hat at which the orifice is opened (the walk starts there "
        "if it is above continuation.start); the material creeps more there and the opening "
        "is smoother (docs/decisions/opening.md)")
    opening_last_step_floors: Positive | None = _field(
        None, "silos and hoppers: null, the step control alone; K, no step of the orifice's "
        "opening goes more than half of the remaining way while its stress is above K outlet "
        "pressure floors, and below the next step sets it to 0. K = 4 opened the hopper and "
        "cone cells of the silo matrix in ~30 % fewer Newton iterations, but failed four of "
        "its 81 cells where the default fails one, halving into folds that a long step "
        "passes (docs/decisions/opening.md, \"The end of the opening\")")
    surcharge_eps_hat: Positive = _field(
        1.0e-4, "developing chute: eps_hat at which the surcharge is walked (the plug is "
        "rigid there; at larger eps it creeps in the ill-posed range and Newton stalls)")


class SolverOptions(_Strict):
    element: Literal["taylor_hood", "p1p1"] = _field(
        "taylor_hood", "velocity/pressure pair: `taylor_hood` P2/P1 (inf-sup stable); `p1p1` "
        "equal-order P1/P1, about 3x fewer dofs, stabilised by a Brezzi-Pitkaranta term "
        "(`equal_order_stabilization`) in the mass equation (exact where grad p = 0, O(h) "
        "otherwise); the velocity error is first order in h larger")
    inertia: bool = _field(True, "keep rho (u.grad)u in the momentum equation")
    nitsche_penalty: Positive = _field(20.0, "gamma_N of the wall penalty gamma_N eta/h_n on u.n "
                                       "(h_n: cell height normal to the wall)")
    friction_threshold: Literal["stress", "nitsche"] = _field(
        "stress", "sigma_n in the Coulomb wall law: 'stress' = -n.sigma.n; 'nitsche' = "
        "-n.sigma.n + gamma_N eta/h_n u.n (optimal velocity L2 rate 3 on slip walls, 2 with "
        "'stress'; at wall inertial numbers far beyond the well-posed range it may converge "
        "to a stuck wall where 'stress' fails)")
    pressure_stabilization: float = _field(
        10.0, "gamma_p of the continuous-interior-penalty term on the pressure in the mass "
        "equation (damps streamwise pressure stripes of developing flows; 0: pure Galerkin, "
        "optimal Taylor-Hood rates; > 0 is consistent to O(h^2) only)", ge=0)
    equal_order_stabilization: Positive = _field(
        0.1, "p1p1 only: alpha of the Brezzi-Pitkaranta term alpha rho h^2/eta grad p . grad q")
    quadrature_degree: int = _field(6, "quadrature degree of every cell and facet integral",
                                    ge=2, le=20)
    kernel_compile_flags: list[str] = _field(
        ["-O3", "-ffast-math", "-fno-finite-math-only", "-g0"],
        "C compiler flags of the residual and Jacobian kernels (dolfinx JIT, cached by flags): "
        "reassociated floating point makes them 2.5x faster than dolfinx's `-O2` (the rates "
        "the same to round-off); NaN and Inf keep their meaning "
        "(docs/decisions/kernel-compile-flags.md). `[-O2, -g0]`: dolfinx's own")
    regularization: Regularization = _field(Regularization(), "regularization of the rheology")
    continuation: Continuation = _field(Continuation(), "continuation in the regularization")
    load_continuation: LoadContinuation = _field(LoadContinuation(), "continuation in a load")
    newton: Newton = _field(Newton(), "nonlinear solver (PETSc SNES newtonls)")
    linear_solver: Literal["mumps", "iterative"] = _field(
        "mumps", "linear solver of each Newton step: `mumps` (LU) or `iterative` (FGMRES with a "
        "Schur fieldsplit: GAMG on the velocity, 1/eta-weighted pressure mass for the Schur "
        "complement; "
        "docs/iterative-solver.md); both can be tuned by `petsc_options`")
    petsc_options: dict[str, str | int | float | bool] = _field(
        {}, "extra PETSc options for the SNES/KSP, without prefix (e.g. `ksp_rtol: 1.0e-10`, "
        "`fieldsplit_u_pc_type: lu`); they override the linear_solver preset")
    accuracy: Positive | None = _field(
        1.0e-3, "relative accuracy asked of a computed discharge rate (silo, hopper): the eps "
        "walk ends once the rate's remaining change in eps, extrapolated from the last stages, "
        "is below it (summary regularization); null: walk to regularization.shear_rate_eps")
    error_estimate: bool = _field(
        True, "computed discharge rates (silo, hopper): estimate the rate's error from the same "
        "case on a mesh twice as coarse (first order) plus the regularisation's remaining "
        "change (summary mass_flow_rate_error_estimate); a second, cheaper solve")
    time_limit_s: Positive = _field(3600.0, "wall-time bound of the Newton/continuation walk; "
                                    "past it the run fails (exit 3)", "s")


class Profile(_Strict):
    name: str = _field(..., "profile_<name>.csv", pattern=r"^[A-Za-z0-9_.-]+$")
    start: tuple[float, float] = _field(..., "first point (x, y); (r, z) when axisymmetric", "m")
    end: tuple[float, float] = _field(..., "last point (x, y); (r, z) when axisymmetric", "m")
    points: int = _field(101, "sample points", ge=2, le=100000)


class Output(_Strict):
    dir: Path | None = _field(None, "output folder (default results/<name>); `--out` overrides")
    vtk: bool = _field(True, "write solution.pvd")
    pictures: bool = _field(True, "write fields.png beside solution.pvd (needs vtk): speed, "
                            "pressure, solid fraction and inertial number; `granflow plot "
                            "RUN_DIR` redraws it")
    profiles: list[Profile] = _field([], "lines along which profile_<name>.csv is sampled")

    @field_validator("profiles")
    @classmethod
    def _unique(cls, profiles: list[Profile]) -> list[Profile]:
        names = [p.name for p in profiles]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"duplicate profile names: {', '.join(duplicates)}")
        return profiles


class Case(_Strict):
    name: str = _field(..., "case name", pattern=r"^[A-Za-z0-9_.-]+$")
    material: Material = _field(Material(), "granular material")
    gravity: tuple[float, float] = _field((0.0, -9.81), "gravity vector; y is up", "m/s^2")
    geometry: Geometry = _field(..., "domain: chute | silo | hopper | msh")
    walls: Wall = _field(..., "side walls (and a hopper's inclined walls)")
    floor: Wall | None = _field(None, "silo floor (default: same as walls)")
    top: Top = _field(Top(), "silo/hopper/developing-chute top")
    flow: Flow | None = _field(None, "imposed flow (chutes); silo/hopper discharge is a result")
    mesh: Mesh = _field(Mesh(), "mesh sizes")
    solver: SolverOptions = _field(SolverOptions(), "element, regularization, continuation, Newton")
    output: Output = _field(Output(), "what a run writes")

    @field_validator("gravity")
    @classmethod
    def _nonzero(cls, gravity: tuple[float, float]) -> tuple[float, float]:
        if math.hypot(*gravity) == 0:
            raise ValueError("gravity must not be zero")
        return gravity

    @model_validator(mode="after")
    def _flow_matches_geometry(self) -> Case:
        chute = self.geometry.kind == "chute"
        if chute and self.flow is None:
            raise ValueError("flow: required for a chute (flow.mass_flow_rate)")
        if self.geometry.kind in ("silo", "hopper") and self.flow is not None:
            raise ValueError(f"flow: a {self.geometry.kind}'s discharge rate is a result, "
                             "not an input; remove the flow section")
        if self.floor is not None and self.geometry.kind != "silo":
            raise ValueError("floor: only read for a silo")
        return self

    @property
    def output_dir(self) -> Path:
        return self.output.dir if self.output.dir is not None else Path("results") / self.name

    @property
    def gravity_magnitude(self) -> float:
        return math.hypot(*self.gravity)


class CaseError(Exception):
    """An invalid case; ``problems`` holds one line per problem."""

    def __init__(self, problems: list[str]) -> None:
        super().__init__("\n".join(problems))
        self.problems = problems


class InvalidInput(ValueError):
    """A validated case that cannot be run as given (exit 2): an output folder that cannot
    be created, a .msh file gmsh cannot read, a mesh above ``mesh.max_cells``. Found only
    when the run starts; ``case_key`` names the key to blame, and the command line puts
    the case file in front, as for ``CaseError``."""

    def __init__(self, case_key: str, message: str) -> None:
        super().__init__(message)
        self.case_key = case_key


def _key_path(loc: tuple[Any, ...]) -> str:
    parts: list[str] = []
    for item in loc:
        if isinstance(item, int):
            parts.append(f"[{item}]")
        elif item in ("chute", "silo", "hopper", "msh") and parts == ["geometry"]:
            continue          # the discriminator's branch name is not a key of the file
        else:
            parts.append(("." if parts else "") + str(item))
    return "".join(parts) or "(top level)"


_KEY_PREFIX = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*): (.*)$", re.DOTALL)


def _split_key(error: dict[str, Any]) -> tuple[tuple[Any, ...], str]:
    """Cross-field checks name their key first ("phi_min: ..."): move it into the path."""
    loc, message = tuple(error["loc"]), _message(error)
    match = _KEY_PREFIX.match(message) if error["type"] == "value_error" else None
    if match:
        return loc + (match.group(1),), match.group(2)
    return loc, message


_UNION_MEMBERS = ("str", "int", "float", "bool")
"""Location tags pydantic adds for the members of a union (``solver.petsc_options`` values)."""


def _problems(err: ValidationError, where: str) -> list[str]:
    """One line per key path, ``"<where>: <key.path>: <problem>"``; the members of a union
    (``solver.petsc_options`` values) fail together but are one problem."""
    groups: dict[str, list[tuple[dict[str, Any], str, bool]]] = {}
    for error in err.errors():
        loc, message = _split_key(error)
        member = bool(loc) and loc[-1] in _UNION_MEMBERS
        groups.setdefault(_key_path(loc[:-1] if member else loc), []).append(
            (error, message, member))
    return [f"{where}: {path}: {_group_message(items)}" for path, items in groups.items()]


def _group_message(items: list[tuple[dict[str, Any], str, bool]]) -> str:
    """The problems at one key path; a failed union says what it accepts."""
    error, _, member = items[0]
    if not member:
        return "; ".join(dict.fromkeys(message for _, message, _ in items))
    finite = any(e["type"] == "finite_number" for e, _, _ in items)
    accepted = "a finite number" if finite else "a string, a number or true/false"
    return f"must be {accepted} (got {error['input']!r})"


def _message(error: dict[str, Any]) -> str:
    kind, msg = error["type"], error["msg"]
    if kind == "extra_forbidden":
        return "unknown key"
    if kind == "missing":
        return "required key is missing"
    if kind == "int_parsing_size":
        return f"too large for an integer (got {error['input']!r})"
    if kind == "union_tag_invalid":
        return f"unknown kind {error['input'].get('kind')!r}; expected chute, silo, hopper or msh"
    if kind == "union_tag_not_found":
        return "needs a 'kind' (chute, silo, hopper or msh)"
    msg = msg.removeprefix("Value error, ")
    if kind not in ("value_error", "assertion_error") and "input" in error:
        msg += f" (got {error['input']!r})"
    return msg


def load_case(path: str | Path) -> Case:
    """Read and validate a case file; raise ``CaseError`` with one line per problem."""
    path = Path(path)
    if not path.is_file():
        raise CaseError([f"{path}: file not found"])
    try:
        data = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        mark = getattr(err, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        raise CaseError([f"{path}: (top level): not valid YAML{where}"]) from None
    if not isinstance(data, dict):
        raise CaseError([f"{path}: (top level): expected a mapping of keys, got "
                         f"{type(data).__name__}"])
    return validate_case(data, str(path), path.parent)


def validate_case(data: dict[str, Any], where: str, folder: Path = Path(".")) -> Case:
    """A case from its parsed keys; CaseError with one line "<where>: key.path: problem"
    per problem. A relative ``geometry.file`` is looked up in ``folder``."""
    try:
        case = Case.model_validate(data)
    except ValidationError as err:
        raise CaseError(_problems(err, where)) from None
    if isinstance(case.geometry, MshGeometry):
        file = case.geometry.file
        msh = file if file.is_absolute() else folder / file
        if not msh.is_file():
            raise CaseError([f"{where}: geometry.file: file not found: {msh}"])
        if case.geometry.axisymmetric:
            _check_half_plane(msh, where)
        case = case.model_copy(update={"geometry": case.geometry.model_copy(update={"file": msh})})
    errors, _ = physical_checks(case)
    if errors:
        raise CaseError([f"{where}: {e}" for e in errors])
    return case


def _check_half_plane(msh: Path, where: str) -> None:
    """CaseError unless the mesh file's nodes lie in x = r >= 0 (to round-off)."""
    import meshio

    try:
        points = meshio.read(msh).points
    except Exception as err:      # meshio raises many kinds; the message names the file
        raise CaseError([f"{where}: geometry.file: cannot read {msh}: {err}"]) from None
    extent = float(np.ptp(points[:, :2], axis=0).max()) if len(points) else 0.0
    if len(points) and points[:, 0].min() < -1e-9 * extent:
        raise CaseError([f"{where}: geometry.file: an axisymmetric mesh lies in the half plane "
                         f"x = r >= 0; {msh} reaches x = {points[:, 0].min():.4g} m"])


def _alignment_checks(case: Case) -> list[str]:
    """Gravity along the walls of a fully developed chute and along the axis of an (r, z)
    case; an (r, z) case's profile lines in the half plane r >= 0."""
    geometry, errors = case.geometry, []
    if geometry.kind == "chute" and geometry.fully_developed and case.gravity[0] != 0:
        errors.append("gravity: a fully developed chute needs gravity along the walls (g_x = 0)")
    elif geometry.axisymmetric and case.gravity[0] != 0:
        errors.append("gravity: an axisymmetric case needs gravity along the axis (g_x = 0)")
    if not geometry.axisymmetric:
        return errors
    for i, line in enumerate(case.output.profiles):
        for end in ("start", "end"):
            if getattr(line, end)[0] < 0:
                errors.append(f"output.profiles[{i}].{end}: an axisymmetric case lives in the "
                              f"half plane x = r >= 0, got x = {getattr(line, end)[0]}")
    return errors


def physical_checks(case: Case) -> tuple[list[str], list[str]]:
    """Errors and warnings ("key.path: message") for physically impossible or doubtful cases."""
    errors: list[str] = []
    warnings: list[str] = []
    rheology = case.material.rheology.build()
    for problem in rheology.check():
        errors.append(f"material.rheology.{problem}")
    if errors:
        return errors, warnings
    if case.material.rheology.model == "custom" and rheology.F_inverse_source is None:
        warnings.append("material.rheology.F_inverse: not given; the 2D solver needs it")
    walls = [("walls", case.walls)] + ([("floor", case.floor)] if case.floor else [])
    G_max = float(rheology.G(1e-9))
    for key, wall in walls:
        if wall.tan_delta is None:
            continue
        where = f"{key}.friction_angle_deg"
        if wall.tan_delta >= G_max:
            errors.append(f"{where}: tan(delta) = {wall.tan_delta:.4g} >= the largest friction "
                          f"the material can carry ({G_max:.4g}, mu_2 for pouliquen): no "
                          "Coulomb-slip solution")
            continue
        phi_wall = float(rheology.G_inverse(wall.tan_delta)[0])
        if phi_wall <= 0.05 * rheology.phi_max:
            errors.append(f"{where}: the wall friction needs solid fraction {phi_wall:.3g} at the "
                          "wall, far below phi_min: no dense-flow solution")
        elif wall.tan_delta <= rheology.G_jammed:
            warnings.append(f"{where}: tan(delta) = {wall.tan_delta:.4g} <= mu_s = "
                            f"{rheology.G_jammed:.4g}: the material slides as a plug, unsheared")
    errors += _cap_checks(case, rheology)
    geometry = case.geometry
    errors += _alignment_checks(case)
    if geometry.kind != "msh":
        _mesh_checks(case, errors, warnings)
    return errors, warnings


def _cap_checks(case: Case, rheology: Rheology) -> list[str]:
    """The solid fraction at the inertial number's cap, F^-1(I_max), the least the forms
    can reach where p vanishes, must be positive (rho = rho_p phi divides nothing, but a
    negative density reverses the mass flux)."""
    if rheology.F_inverse_source is None:
        return []
    cap = case.solver.regularization.inertial_number_cap
    with np.errstate(all="ignore"):
        phi = float(rheology.F_inverse(np.float64(cap)))
        empty = float(rheology.F(np.float64(0.0)))    # the inertial number at phi = 0
    if np.isfinite(phi) and phi > 0:
        return []
    return [f"solver.regularization.inertial_number_cap: the solid fraction at the cap "
            f"I_max = {cap:g} is F^-1(I_max) = {phi:.3g}, not positive: set the cap below "
            f"F(0) = {empty:.3g}"]


def _mesh_checks(case: Case, errors: list[str], warnings: list[str]) -> None:
    """Mesh sizes against a built-in geometry, and the cells they ask for
    (``solver.resources``): a size typo must not start an hours-long meshing."""
    from solver.resources import estimate

    geometry, mesh = case.geometry, case.mesh
    sizes = [getattr(geometry, k) for k in ("width", "length", "height", "orifice_width",
                                            "outlet_width") if hasattr(geometry, k)]
    smallest, largest = min(sizes), max(sizes)
    if mesh.wall_cell_size > 0.5 * smallest:
        errors.append(f"mesh.wall_cell_size: {mesh.wall_cell_size} m does not resolve the "
                      f"geometry (smallest dimension {smallest} m)")
    elif mesh.cell_size > largest:
        errors.append(f"mesh.cell_size: {mesh.cell_size} m is larger than the geometry "
                      f"(largest dimension {largest} m)")
    else:
        excess = estimate(case).excess(mesh.max_cells)
        if excess:
            errors.append(f"mesh: cell_size {mesh.cell_size:g} m and wall_cell_size "
                          f"{mesh.wall_cell_size:g} m give {excess}")
    if case.material.grain_diameter > 0.5 * smallest:
        warnings.append("material.grain_diameter: grains are not small against the geometry; "
                        "the continuum model is doubtful")
