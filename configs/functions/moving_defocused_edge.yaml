# Closed-form integrand 'moving_defocused_edge' (exact per-pixel image known): see oracles/functions.py.
oracle: {type: function, name: moving_defocused_edge}
image: {width: 64, height: 64}
samples: {spp: 4}
sampler: {type: kdpar}
executor: {type: serial}
output: {dir: ../../out/functions/moving_defocused_edge}
seed: 0
regression:
  reference: ../refs/functions/moving_defocused_edge_64.exr
  overrides: {image.width: 64, image.height: 64, samples.spp: 16}
  metric: relmse
  max: 0.0025   # 1.5 x kdpar's worst of 16 seeds (docs/regression_bounds.md)
