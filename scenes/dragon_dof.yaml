# dragon_dof (the paper's Fig. 6): a detailed mesh with depth of field (4-D: x, y, lens).
# The paper's dragon is replaced by a generated spiky, grooved torus knot of 262 144
# triangles (see oracles/analytic/meshgen.py), built on first use and cached.
camera:
  position: [0, 1.6, 4.6]
  look_at: [0, 0.2, 1.2]
  up: [0, 1, 0]
  fov: 42
  aperture: 0.06
  # focus_distance defaults to |look_at - position|: the front of the knot
background: [0.03, 0.03, 0.05]
materials:
  scales: {type: glossy, color: [0.5, 0.45, 0.3], exponent: 40, diffuse: [0.55, 0.42, 0.12]}
  floor:  {type: diffuse, checker: {colors: [[0.7, 0.7, 0.7], [0.12, 0.12, 0.14]], scale: 0.4}}
objects:
  - type: mesh
    generator: {type: knot, p: 2, q: 3, segments: 2048, sides: 64, tube: 0.18, spikes: 180,
                spike_height: 0.9, ridges: 24, ridge_depth: 0.08}
    scale: 0.55
    translate: [0, 0.25, 0]
    material: scales
  - {type: plane, point: [0, -0.5, 0], normal: [0, 1, 0], material: floor}
lights:
  - {type: point, position: [3, 6, 5], intensity: [60, 57, 52]}
  - {type: point, position: [-5, 3, 1], intensity: [15, 16, 20]}
