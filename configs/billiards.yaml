# billiards at the paper's resolution and spp (scale it down with --set image.width=...).
scene: ../scenes/billiards.yaml
oracle: {type: analytic}
image: {width: 1024, height: 1024}
samples: {spp: 4}
sampler: {type: kdpar}
executor: {type: process}
output: {dir: ../out/billiards}
seed: 0
regression:
  reference: refs/scenes/billiards_64.exr
  overrides: {image.width: 64, image.height: 64, samples.spp: 64, executor.type: serial}
  metric: relmse
  max: 5.2e-05   # 1.5 x kdpar's worst of 16 seeds (docs/regression_bounds.md)
  reference_spp: 1024
