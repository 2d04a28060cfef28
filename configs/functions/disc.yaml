# Closed-form integrand 'disc' (exact per-pixel image known): see oracles/functions.py.
oracle: {type: function, name: disc}
image: {width: 64, height: 64}
samples: {spp: 4}
sampler: {type: kdpar}
executor: {type: serial}
output: {dir: ../../out/functions/disc}
seed: 0
regression:
  reference: ../refs/functions/disc_64.exr
  overrides: {image.width: 64, image.height: 64, samples.spp: 16}
  metric: relmse
  max: 2.3e-05   # 1.5 x kdpar's worst of 16 seeds (docs/regression_bounds.md)
