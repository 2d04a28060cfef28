# seven_d at a working size (scale it with --set image.width=...); see scenes/seven_d.yaml.
scene: ../scenes/seven_d.yaml
oracle: {type: analytic}
image: {width: 256, height: 256}
samples: {spp: 8}
sampler: {type: kdpar}
executor: {type: process}
output: {dir: ../out/seven_d}
seed: 0
regression:
  reference: refs/scenes/seven_d_64.exr
  overrides: {image.width: 64, image.height: 64, samples.spp: 32, executor.type: serial}
  metric: relmse
  max: 0.0006   # 1.5 x kdpar's worst of 16 seeds (docs/regression_bounds.md)
  reference_spp: 1024
