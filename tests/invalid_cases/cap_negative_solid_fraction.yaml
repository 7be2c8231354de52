# expect: solver.regularization.inertial_number_cap
name: bad
geometry: {kind: chute, width: 0.05, length: 0.02}
walls: {friction_angle_deg: 25.0}
flow: {mass_flow_rate: 20.0}
material: {rheology: {phi_max: 0.6, phi_min: 0.35}}
