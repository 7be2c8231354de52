# expect: output.profiles[0].start
name: bad
geometry: {kind: chute, width: 0.05, length: 0.02, axisymmetric: true}
walls: {friction_angle_deg: 25.0}
flow: {mass_flow_rate: 0.6}
output:
  profiles:
    - {name: across, start: [-0.025, 0.01], end: [0.025, 0.01]}
