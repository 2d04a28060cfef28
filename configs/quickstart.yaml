# Quickstart: small and fast, rendered by `make demo`.
oracle: {type: function, name: disc}
image: {width: 256, height: 256}
samples: {spp: 4}
sampler: {type: sobol}
executor: {type: serial}
output: {dir: ../out/quickstart}
seed: 0
