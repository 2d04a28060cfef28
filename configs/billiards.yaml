# billiards at the paper's resolution and spp (scale it down with --set image.width=...).
scene: ../scenes/billiards.yaml
oracle: {type: analytic}
image: {width: 1024, height: 1024}
samples: {spp: 4}
sampler: {type: sobol}
executor: {type: serial}
output: {dir: ../out/billiards}
seed: 0
regression:
  reference: refs/scenes/billiards_64.exr
  overrides: {image.width: 64, image.height: 64, samples.spp: 64, executor.type: serial}
  metric: relmse
  max: 0.00099   # 1.5 x the worst of 16 seeds (benchmarks/regression_bounds.py)
  reference_spp: 1024
