# street at the paper's resolution and spp (scale it down with --set image.width=...).
scene: ../scenes/street.yaml
oracle: {type: analytic}
image: {width: 1024, height: 1024}
samples: {spp: 16}
sampler: {type: kdpar}
executor: {type: process}
output: {dir: ../out/street}
seed: 0
regression:
  reference: refs/scenes/street_64.exr
  overrides: {image.width: 64, image.height: 64, samples.spp: 64, executor.type: serial}
  metric: relmse
  max: 0.00059   # 1.5 x kdpar's worst of 16 seeds (docs/regression_bounds.md)
  reference_spp: 1024
