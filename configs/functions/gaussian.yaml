# Closed-form integrand 'gaussian' (exact per-pixel image known): see oracles/functions.py.
oracle: {type: function, name: gaussian}
image: {width: 64, height: 64}
samples: {spp: 4}
# kdpar, like every closed-form config, so that its check guards kdpar. But this is the
# one case where kdpar loses: a smooth integrand with no edge, where Owen-scrambled Sobol
# converges faster than 1/N (kdpar relMSE 1.5x / 7x / 85x Sobol's at 4 / 16 / 64 spp,
# pixel_adaptive alike; docs/quality.md). For such a scene: --set sampler.type=sobol.
sampler: {type: kdpar}
executor: {type: serial}
output: {dir: ../../out/functions/gaussian}
seed: 0
regression:
  reference: ../refs/functions/gaussian_64.exr
  overrides: {image.width: 64, image.height: 64, samples.spp: 16}
  metric: relmse
  max: 2.1e-08   # 1.5 x kdpar's worst of 16 seeds (docs/regression_bounds.md)
