# Closed-form integrand 'soft_shadow' (exact per-pixel image known): see oracles/functions.py.
oracle: {type: function, name: soft_shadow}
image: {width: 64, height: 64}
samples: {spp: 4}
sampler: {type: kdpar}
executor: {type: serial}
output: {dir: ../../out/functions/soft_shadow}
seed: 0
regression:
  reference: ../refs/functions/soft_shadow_64.exr
  overrides: {image.width: 64, image.height: 64, samples.spp: 16}
  metric: relmse
  max: 0.00074   # 1.5 x kdpar's worst of 16 seeds (docs/regression_bounds.md)
