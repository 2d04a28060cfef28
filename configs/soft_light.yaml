# soft_light at a working size (scale it with --set image.width=...); see scenes/soft_light.yaml.
scene: ../scenes/soft_light.yaml
oracle: {type: analytic}
image: {width: 256, height: 256}
samples: {spp: 8}
sampler: {type: kdpar}
executor: {type: process}
output: {dir: ../out/soft_light}
seed: 0
regression:
  reference: refs/scenes/soft_light_64.exr
  overrides: {image.width: 64, image.height: 64, samples.spp: 32, executor.type: serial}
  metric: relmse
  max: 5.5e-06   # 1.5 x kdpar's worst of 16 seeds (docs/regression_bounds.md)
  reference_spp: 1024
