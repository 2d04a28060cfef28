# Quickstart: three spheres on a checkered floor, one point light (2-D: x, y only).
camera:
  position: [0, 1.2, 5]
  look_at: [0, 0.5, 0]
  up: [0, 1, 0]
  fov: 40
background: [0.05, 0.06, 0.09]
materials:
  red:    {type: diffuse, color: [0.8, 0.15, 0.1]}
  floor:  {type: diffuse, checker: {colors: [[0.85, 0.85, 0.85], [0.15, 0.15, 0.15]], scale: 0.5}}
  shiny:  {type: glossy, color: [0.6, 0.6, 0.6], exponent: 80, diffuse: [0.1, 0.25, 0.7]}
  mirror: {type: mirror, color: [0.9, 0.9, 0.9]}
objects:
  - {type: sphere, center: [-1.3, 0.5, 0], radius: 0.5, material: red}
  - {type: sphere, center: [0, 0.6, -0.6], radius: 0.6, material: mirror}
  - {type: sphere, center: [1.3, 0.5, 0], radius: 0.5, material: shiny}
  - {type: plane, point: [0, 0, 0], normal: [0, 1, 0], material: floor}
lights:
  - {type: point, position: [3, 5, 4], intensity: [40, 40, 40]}
  - {type: point, position: [-4, 3, 2], intensity: [8, 8, 10]}
