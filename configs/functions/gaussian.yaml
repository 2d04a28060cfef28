# Closed-form integrand 'gaussian' (exact per-pixel image known): see oracles/functions.py.
oracle: {type: function, name: gaussian}
image: {width: 64, height: 64}
samples: {spp: 4}
sampler: {type: sobol}
executor: {type: serial}
output: {dir: ../../out/functions/gaussian}
seed: 0
regression:
  reference: ../refs/functions/gaussian_64.exr
  overrides: {image.width: 64, image.height: 64, samples.spp: 16}
  metric: relmse
  max: 1.1e-07   # 1.5 x the worst of 16 seeds (docs/regression_bounds.md)
