# street at the paper's resolution and spp (scale it down with --set image.width=...).
scene: ../scenes/street.yaml
oracle: {type: analytic}
image: {width: 1024, height: 1024}
samples: {spp: 16}
sampler: {type: sobol}
executor: {type: serial}
output: {dir: ../out/street}
seed: 0
