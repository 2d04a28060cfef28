# three_balls (the paper's Fig. 8a): three balls moving at different speeds, motion blur.
# Dimensions: x, y, t.
camera:
  position: [0, 1.6, 6]
  look_at: [0, 0.7, 0]
  up: [0, 1, 0]
  fov: 35
  shutter: [0.0, 1.0]
background: [0.04, 0.05, 0.08]
materials:
  red:    {type: diffuse, color: [0.85, 0.12, 0.1]}
  green:  {type: glossy, color: [0.5, 0.5, 0.5], exponent: 60, diffuse: [0.1, 0.6, 0.15]}
  blue:   {type: diffuse, color: [0.15, 0.3, 0.95]}
  floor:  {type: diffuse, checker: {colors: [[0.8, 0.8, 0.75], [0.2, 0.2, 0.22]], scale: 0.5}}
  wall:   {type: diffuse, color: [0.6, 0.6, 0.62]}
objects:
  # velocity in world units per unit of shutter time (the shutter is [0, 1])
  - {type: sphere, center: [-1.35, 0.5, 0.4], radius: 0.5, material: red, velocity: [0.1, 0, 0]}
  - {type: sphere, center: [-0.3, 0.7, -0.8], radius: 0.7, material: green, velocity: [0.35, 0.1, 0]}
  - {type: sphere, center: [0.5, 0.4, 1.3], radius: 0.4, material: blue, velocity: [0.8, 0, 0]}
  - {type: plane, point: [0, 0, 0], normal: [0, 1, 0], material: floor}
  - {type: plane, point: [0, 0, -3], normal: [0, 0, 1], material: wall}
lights:
  - {type: point, position: [2.5, 5, 4], intensity: [45, 44, 40]}
  - {type: point, position: [-4, 3, 3], intensity: [10, 10, 12]}
