# dragon_dof at the paper's resolution and spp (scale it down with --set image.width=...).
scene: ../scenes/dragon_dof.yaml
oracle: {type: analytic}
image: {width: 300, height: 300}
samples: {spp: 4}
sampler: {type: sobol}
executor: {type: serial}
output: {dir: ../out/dragon_dof}
seed: 0
