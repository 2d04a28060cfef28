# Closed-form integrand 'edge' (exact per-pixel image known): see oracles/functions.py.
oracle: {type: function, name: edge}
image: {width: 64, height: 64}
samples: {spp: 4}
sampler: {type: sobol}
executor: {type: serial}
output: {dir: ../../out/functions/edge}
seed: 0
