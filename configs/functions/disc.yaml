# Closed-form integrand 'disc' (exact per-pixel image known): see oracles/functions.py.
oracle: {type: function, name: disc}
image: {width: 64, height: 64}
samples: {spp: 4}
sampler: {type: sobol}
executor: {type: serial}
output: {dir: ../../out/functions/disc}
seed: 0
