# three_balls at the paper's resolution and spp (scale it down with --set image.width=...).
scene: ../scenes/three_balls.yaml
oracle: {type: analytic}
image: {width: 400, height: 400}
samples: {spp: 8}
sampler: {type: kdpar}
executor: {type: process}
output: {dir: ../out/three_balls}
seed: 0
regression:
  reference: refs/scenes/three_balls_64.exr
  overrides: {image.width: 64, image.height: 64, samples.spp: 64, executor.type: serial}
  metric: relmse
  max: 3.5e-05   # 1.5 x kdpar's worst of 16 seeds (docs/regression_bounds.md)
  reference_spp: 1024
