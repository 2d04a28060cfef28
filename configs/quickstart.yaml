# Quickstart: small and fast, rendered by `make demo` (the analytic tracer, 2-D scene).
scene: ../scenes/quickstart.yaml
oracle: {type: analytic}
image: {width: 256, height: 192}
samples: {spp: 4}
sampler: {type: sobol}
executor: {type: serial}
output: {dir: ../out/quickstart}
seed: 0
