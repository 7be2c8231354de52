# expect: geometry.boundaries
name: bad
geometry:
  kind: msh
  file: half_plane.msh
  axisymmetric: true
  boundaries: {wall: [wall], symmetry: [axis], inlet: [top], outlet: [bottom]}
walls: {friction_angle_deg: 25.0}
flow: {mass_flow_rate: 0.6}
