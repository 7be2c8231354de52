# Fully developed vertical pipe with a Coulomb wall: the axisymmetric verification case.
# Solved in the (r, z) half plane (x = r, y = z, the axis x = 0 carries u_r = 0); the
# solution is invariant along the pipe and equals the pipe's exact 1D solution
# (granflow reference cases/pipe_fully_developed.yaml writes it for comparison).
name: pipe_fully_developed
material:
  grain_diameter: 1.0e-3      # d [m]
  grain_density: 2500.0       # rho_p [kg/m^3]
  rheology: {model: pouliquen, mu_s_deg: 20.9, mu_2_deg: 32.76, I0: 0.279, phi_max: 0.6, phi_min: 0.5}
gravity: [0.0, -9.81]         # m/s^2, along the axis
geometry:
  kind: chute
  axisymmetric: true          # a round pipe of diameter W
  width: 0.05                 # W = 50 d [m]: wall at r = 25 mm
  length: 0.02                # [m]
  fully_developed: true       # ends share one unknown normal traction
walls:
  friction_angle_deg: 25.0    # Coulomb wall
flow:
  mass_flow_rate: 0.6         # kg/s, whole circle: slip branch (threshold 0.278 kg/s)
mesh:
  cell_size: 1.0e-3           # core [m]
  wall_cell_size: 2.5e-4      # near the wall [m]
output:
  dir: results/pipe_fully_developed
  profiles:
    - {name: mid, start: [0.0, 0.01], end: [0.025, 0.01], points: 201}
