# mesh_checker at a working size (scale it with --set image.width=...); see scenes/mesh_checker.yaml.
scene: ../scenes/mesh_checker.yaml
oracle: {type: analytic}
image: {width: 256, height: 256}
samples: {spp: 8}
sampler: {type: kdpar}
executor: {type: process}
output: {dir: ../out/mesh_checker}
seed: 0
regression:
  reference: refs/scenes/mesh_checker_64.exr
  overrides: {image.width: 64, image.height: 64, samples.spp: 32, executor.type: serial}
  metric: relmse
  max: 0.00094   # 1.5 x kdpar's worst of 16 seeds (docs/regression_bounds.md)
  reference_spp: 1024
