# street (the paper's Fig. 8c): a car in focus and at rest in front of a fast-moving,
# defocused street (the camera tracks the car): motion blur and depth of field together.
# Dimensions: x, y, t, lens_u, lens_v.
camera:
  position: [0.8, 1.3, 6.5]
  look_at: [0, 0.6, 0]
  up: [0, 1, 0]
  fov: 36
  aperture: 0.12
  # focus_distance defaults to |look_at - position|: the car
  shutter: [0.0, 1.0]
background: [0.45, 0.6, 0.85]
materials:
  body:     {type: glossy, color: [0.6, 0.6, 0.6], exponent: 120, diffuse: [0.7, 0.08, 0.05]}
  glass:    {type: mirror, color: [0.35, 0.4, 0.45]}
  tyre:     {type: diffuse, color: [0.04, 0.04, 0.04]}
  lamp:     {type: emissive, radiance: [4, 3.8, 3]}
  road:     {type: diffuse, checker: {colors: [[0.3, 0.3, 0.32], [0.18, 0.18, 0.2]], scale: 1.5}}
  curb:     {type: diffuse, color: [0.6, 0.6, 0.58]}
  brick:    {type: diffuse, checker: {colors: [[0.6, 0.3, 0.2], [0.45, 0.2, 0.12]], scale: 0.7}}
  concrete: {type: diffuse, checker: {colors: [[0.7, 0.7, 0.72], [0.25, 0.3, 0.4]], scale: 0.9}}
  tree:     {type: diffuse, color: [0.15, 0.45, 0.12]}
  bark:     {type: diffuse, color: [0.3, 0.2, 0.1]}
objects:
  # the car: at rest, in focus
  - {type: box, min: [-1.1, 0.3, -0.55], max: [1.1, 0.75, 0.55], material: body}
  - {type: box, min: [-0.6, 0.75, -0.5], max: [0.55, 1.15, 0.5], material: glass}
  - {type: sphere, center: [-0.7, 0.28, 0.56], radius: 0.28, material: tyre}
  - {type: sphere, center: [0.7, 0.28, 0.56], radius: 0.28, material: tyre}
  - {type: sphere, center: [-0.7, 0.28, -0.56], radius: 0.28, material: tyre}
  - {type: sphere, center: [0.7, 0.28, -0.56], radius: 0.28, material: tyre}
  - {type: quad, corner: [1.101, 0.5, 0.3], edge_u: [0, 0, -0.6], edge_v: [0, 0.15, 0], material: lamp}
  # the street: moving towards -x at 2.5 units per shutter
  - {type: quad, corner: [-60, 0, -40], edge_u: [120, 0, 0], edge_v: [0, 0, 48], material: road, velocity: [-2.5, 0, 0]}
  - {type: box, min: [-60, 0, -5], max: [60, 0.15, -3.5], material: curb, velocity: [-2.5, 0, 0]}
  - {type: box, min: [-9, 0, -14], max: [-4, 6, -7], material: brick, velocity: [-2.5, 0, 0]}
  - {type: box, min: [-3, 0, -16], max: [2, 9, -9], material: concrete, velocity: [-2.5, 0, 0]}
  - {type: box, min: [3, 0, -13], max: [8, 5, -7.5], material: brick, velocity: [-2.5, 0, 0]}
  - {type: box, min: [9, 0, -15], max: [14, 8, -8], material: concrete, velocity: [-2.5, 0, 0]}
  - {type: box, min: [-3.35, 0, -5.65], max: [-3.05, 1.5, -5.35], material: bark, velocity: [-2.5, 0, 0]}
  - {type: box, min: [2.45, 0, -5.75], max: [2.75, 1.4, -5.45], material: bark, velocity: [-2.5, 0, 0]}
  - {type: box, min: [7.25, 0, -5.55], max: [7.55, 1.5, -5.25], material: bark, velocity: [-2.5, 0, 0]}
  - {type: sphere, center: [-3.2, 2.2, -5.5], radius: 0.9, material: tree, velocity: [-2.5, 0, 0]}
  - {type: sphere, center: [2.6, 2.0, -5.6], radius: 0.8, material: tree, velocity: [-2.5, 0, 0]}
  - {type: sphere, center: [7.4, 2.3, -5.4], radius: 0.9, material: tree, velocity: [-2.5, 0, 0]}
lights:
  - {type: point, position: [15, 25, 18], intensity: [1800, 1700, 1500]}
  - {type: point, position: [-10, 8, 10], intensity: [120, 130, 150]}
