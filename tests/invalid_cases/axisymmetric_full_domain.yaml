# expect: geometry.symmetry
name: bad
geometry: {kind: silo, width: 0.1, height: 0.2, orifice_width: 0.02, symmetry: false, axisymmetric: true}
walls: {friction_angle_deg: 25.0}
