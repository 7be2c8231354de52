# Round flat-bottomed silo discharging through a round central orifice (issue 14): the
# silo_flat scene in the (r, z) half plane of the cylinder (x = r, y = z; the axis x = 0
# carries u_r = 0). The orifice is traction free, the top keeps the fill level
# (surcharge, inflow allowed), wall and floor are Coulomb. The discharge rate is a result
# (summary mass_flow_rate, kg/s for the whole circle), to compare with Beverloo's 3D law
# W = C rho_b sqrt(g) (D - k d)^(5/2).
name: silo_axisymmetric
material:
  grain_diameter: 1.0e-3
  grain_density: 2500.0
  rheology: {model: pouliquen, mu_s_deg: 20.9, mu_2_deg: 32.76, I0: 0.279, phi_max: 0.6, phi_min: 0.5}
gravity: [0.0, -9.81]
geometry:
  kind: silo
  axisymmetric: true          # a cylinder of diameter W, a round orifice of diameter D
  width: 0.1                  # W = 100 d
  height: 0.2                 # fill height
  orifice_width: 0.02         # D = 20 d
walls:
  friction_angle_deg: 25.0
floor:
  friction_angle_deg: 25.0
top:
  surcharge: 50.0             # Pa; inflow allowed through the top
mesh:
  cell_size: 5.0e-3
  wall_cell_size: 1.25e-3
output:
  dir: results/silo_axisymmetric
  profiles:
    - {name: orifice, start: [0.0, 0.0], end: [0.01, 0.0], points: 101}
    - {name: axis, start: [0.0, 0.0], end: [0.0, 0.2], points: 401}
    - {name: wall, start: [0.05, 0.0], end: [0.05, 0.2], points: 401}
    - {name: mid, start: [0.0, 0.1], end: [0.05, 0.1], points: 201}
solver:
  regularization:
    outlet_floor: 1.5         # kappa of the free orifice's pressure floor (1.125 rho_p g d on
                              # this mesh): the default 1 stalls the eps walk at 1.15e-3 here
                              # (line search failures, exit 3; measured). A last resort
                              # to get this case through, not a fix at the cause.
    edge_floor: 5.0           # the floor raised to 5 rho_b g d at the orifice's edge, decaying
                              # over a grain: without it D = 25 d and the orifice's finer
                              # meshes stall at the opening's end (measured;
                              # docs/decisions/orifice.md, "The orifice's edge floor").
                              # A setting of this case, not a default: over the planar
                              # scenes and the cone it stalls as many cells as it converges.
    shear_rate_resolution: 0.125  # the shear rate's cell term, (0.125 h)^2 2 grad D : grad D
                              # in |gamma_dot|_eps^2: resolves the stagnant zone's edge, where
                              # the eps walk of this scene fails without it at H = 1.5 W and on
                              # the sqrt(2) and 2x finer meshes (near eps_hat 1e-3; measured,
                              # docs/decisions/shear-rate-resolution.md). O(h^2); -0.7 % on the
                              # rate at D = 20 d. A setting of this case, as the edge floor.
