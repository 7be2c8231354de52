name: silo_bev
material:
  grain_diameter: 1.0e-3
  grain_density: 2500.0
  rheology: {model: pouliquen, mu_s_deg: 20.9, mu_2_deg: 32.76, I0: 0.279, phi_max: 0.6, phi_min: 0.5}
gravity: [0.0, -9.81]
geometry: {kind: silo, width: 0.1, height: 0.1, orifice_width: 0.02, symmetry: true}
walls: {friction_angle_deg: 25.0}
floor: {friction_angle_deg: 25.0}
top: {surcharge: 50.0}
mesh: {cell_size: 1.0e-2, wall_cell_size: 1.25e-3}
output: {vtk: false}
solver:
  regularization: {pressure_floor: 1.0}
