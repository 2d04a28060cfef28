# Quickstart: small and fast, rendered by `make demo` (the analytic tracer, 2-D scene).
scene: ../scenes/quickstart.yaml
oracle: {type: analytic}
image: {width: 256, height: 192}
samples: {spp: 4}
sampler: {type: sobol}
executor: {type: serial}
output: {dir: ../out/quickstart}
seed: 0
regression:
  reference: refs/scenes/quickstart_64.exr
  overrides: {image.width: 64, image.height: 64, samples.spp: 64, executor.type: serial}
  metric: relmse
  max: 7.6e-05   # 1.5 x the worst of 16 seeds (benchmarks/regression_bounds.py)
  reference_spp: 1024
