# Conical hopper discharging through a round traction-free outlet (issue 14): the hopper
# scene in the (r, z) half plane (x = r, y = z; the axis x = 0 carries u_r = 0): a cone
# of half-angle half_angle_deg from the outlet of diameter D up to the cylinder of
# diameter `width`, which rises to the top (surcharge, inflow allowed). Coulomb walls.
# The discharge rate is a result (summary mass_flow_rate, kg/s for the whole circle).
name: hopper_conical
material:
  grain_diameter: 1.0e-3
  grain_density: 2500.0
  rheology: {model: pouliquen, mu_s_deg: 20.9, mu_2_deg: 32.76, I0: 0.279, phi_max: 0.6, phi_min: 0.5}
gravity: [0.0, -9.81]
geometry:
  kind: hopper
  axisymmetric: true          # a cone to a round outlet, under a cylinder
  width: 0.1                  # cylinder diameter
  height: 0.2                 # fill height above the outlet
  outlet_width: 0.02          # D = 20 d
  half_angle_deg: 30.0        # the cone reaches the cylinder at y = 69 mm
walls:
  friction_angle_deg: 25.0
top:
  surcharge: 50.0             # Pa; inflow allowed through the top
mesh:
  cell_size: 5.0e-3
  wall_cell_size: 1.25e-3
output:
  dir: results/hopper_conical
  profiles:
    - {name: outlet, start: [0.0, 0.0], end: [0.01, 0.0], points: 101}
    - {name: axis, start: [0.0, 0.0], end: [0.0, 0.2], points: 401}
    - {name: mid, start: [0.0, 0.1], end: [0.05, 0.1], points: 201}
    - {name: throat, start: [0.0, 0.02], end: [0.02154700538, 0.02], points: 101}
