# expect: gravity
name: bad
gravity: [1.0, -9.81]
geometry: {kind: hopper, width: 0.1, height: 0.2, outlet_width: 0.02, half_angle_deg: 30.0, axisymmetric: true}
walls: {friction_angle_deg: 25.0}
