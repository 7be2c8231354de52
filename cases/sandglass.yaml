# Basilisk's granular_sandglass (sandbox/M1EMN/Exemples/granular_sandglass.c, granular.h)
# as a granflow silo: same material, geometry and walls, in Basilisk's units (d = 1/30,
# g = 1, bulk density 1 at phi_max). Basilisk drains a full silo (transient, VOF) and reports
# the maximum instantaneous rate Q; granflow is steady and keeps the fill level through a
# free top (surcharge 0, inflow allowed). With bulk density rho_p phi_max = 1,
# summary mass_flow_rate (whole width, per unit depth) compares directly with Basilisk's
# volumetric Q. Published table (LEVEL 7): docs/silo/sandglass/. Its six orifices:
# half-widths W = 0.157, 0.235125, 0.31325, 0.391375, 0.4695, 0.547625 (orifice_width = 2 W).
name: sandglass
material:
  grain_diameter: 0.0333333333333333   # d = 1/30
  grain_density: 1.6666666666666667    # 1/0.6: rho_p phi_max = 1, Basilisk's grain density
  rheology: {model: pouliquen, mu_s: 0.32, mu_2: 0.60, I0: 0.4, phi_max: 0.6, phi_min: 0.55}
gravity: [0.0, -1.0]
geometry:
  kind: silo
  width: 5.0                  # Basilisk's L0 = 5
  height: 4.5                 # H0 = 4.5 (Basilisk's initial fill)
  orifice_width: 0.6265       # 2 W, W = 0.31325 (the table's third orifice)
  symmetry: true
walls: {no_slip: true}        # Basilisk: u.n = u.t = 0 on the sides
floor: {no_slip: true}        # and on the floor outside the hole
top: {surcharge: 0.0}         # free top, grains fed at rest (keeps the fill level)
mesh:
  cell_size: 0.1
  wall_cell_size: 0.025
output:
  dir: results/sandglass
  profiles:
    - {name: orifice, start: [0.0, 0.0], end: [0.31325, 0.0], points: 101}
    - {name: axis, start: [0.0, 0.0], end: [0.0, 4.5], points: 451}
