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
