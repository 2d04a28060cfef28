# Closed-form integrand 'blurred_shadow' (exact per-pixel image known): see oracles/functions.py.
oracle: {type: function, name: blurred_shadow}
image: {width: 64, height: 64}
samples: {spp: 4}
sampler: {type: kdpar}
executor: {type: serial}
output: {dir: ../../out/functions/blurred_shadow}
seed: 0
regression:
  reference: ../refs/functions/blurred_shadow_64.exr
  overrides: {image.width: 64, image.height: 64, samples.spp: 16}
  metric: relmse
  max: 0.0012   # 1.5 x kdpar's worst of 16 seeds (docs/regression_bounds.md)
