# billiards (the paper's Fig. 8b): balls on a pool table, the camera focused on the purple
# ball in the centre, an area light above: depth of field and soft shadows.
# Dimensions: x, y, lens_u, lens_v, light_u, light_v.
camera:
  position: [0, 1.25, 2.6]
  look_at: [0, 0.1, 0]
  up: [0, 1, 0]
  fov: 38
  aperture: 0.045
  # focus_distance defaults to |look_at - position|: the purple ball
background: [0.02, 0.02, 0.03]
materials:
  felt:   {type: diffuse, color: [0.05, 0.38, 0.12]}
  rail:   {type: diffuse, color: [0.35, 0.16, 0.06]}
  floor:  {type: diffuse, checker: {colors: [[0.35, 0.3, 0.25], [0.18, 0.15, 0.12]], scale: 0.6}}
  purple: {type: glossy, color: [0.7, 0.7, 0.7], exponent: 200, diffuse: [0.35, 0.05, 0.5]}
  white:  {type: glossy, color: [0.7, 0.7, 0.7], exponent: 200, diffuse: [0.85, 0.85, 0.8]}
  yellow: {type: glossy, color: [0.7, 0.7, 0.7], exponent: 200, diffuse: [0.85, 0.7, 0.05]}
  red:    {type: glossy, color: [0.7, 0.7, 0.7], exponent: 200, diffuse: [0.75, 0.06, 0.04]}
  blue:   {type: glossy, color: [0.7, 0.7, 0.7], exponent: 200, diffuse: [0.05, 0.12, 0.7]}
  orange: {type: glossy, color: [0.7, 0.7, 0.7], exponent: 200, diffuse: [0.9, 0.35, 0.03]}
  black:  {type: glossy, color: [0.7, 0.7, 0.7], exponent: 200, diffuse: [0.02, 0.02, 0.02]}
  lamp:   {type: emissive, radiance: [6, 5.6, 5]}
objects:
  - {type: box, min: [-1.3, -0.5, -2.2], max: [1.3, 0.0, 1.2], material: felt}
  - {type: box, min: [-1.45, -0.5, -2.35], max: [-1.3, 0.07, 1.35], material: rail}
  - {type: box, min: [1.3, -0.5, -2.35], max: [1.45, 0.07, 1.35], material: rail}
  - {type: box, min: [-1.45, -0.5, -2.35], max: [1.45, 0.07, -2.2], material: rail}
  - {type: box, min: [-1.45, -0.5, 1.2], max: [1.45, 0.07, 1.35], material: rail}
  - {type: plane, point: [0, -0.9, 0], normal: [0, 1, 0], material: floor}
  - {type: sphere, center: [0, 0.1, 0], radius: 0.1, material: purple}
  - {type: sphere, center: [0.35, 0.1, 0.9], radius: 0.1, material: white}
  - {type: sphere, center: [-0.3, 0.1, 0.55], radius: 0.1, material: yellow}
  - {type: sphere, center: [0.45, 0.1, 0.25], radius: 0.1, material: red}
  - {type: sphere, center: [-0.55, 0.1, -0.45], radius: 0.1, material: blue}
  - {type: sphere, center: [0.2, 0.1, -0.8], radius: 0.1, material: orange}
  - {type: sphere, center: [-0.15, 0.1, -1.4], radius: 0.1, material: black}
  - {type: sphere, center: [0.7, 0.1, -1.7], radius: 0.1, material: red}
  - {type: sphere, center: [-0.8, 0.1, -1.1], radius: 0.1, material: white}
  # the lamp's visible face, just behind the (invisible) area light
  - {type: quad, corner: [-0.6, 2.201, -0.9], edge_u: [1.2, 0, 0], edge_v: [0, 0, 0.8], material: lamp}
lights:
  - {type: area, corner: [-0.6, 2.2, -0.9], edge_u: [1.2, 0, 0], edge_v: [0, 0, 0.8], radiance: [6, 5.6, 5]}
