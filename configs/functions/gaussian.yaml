# Closed-form integrand 'gaussian' (exact per-pixel image known): see oracles/functions.py.
oracle: {type: function, name: gaussian}
image: {width: 64, height: 64}
samples: {spp: 4}
sampler: {type: sobol}
executor: {type: serial}
output: {dir: ../../out/functions/gaussian}
seed: 0
