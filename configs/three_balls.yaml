# three_balls at the paper's resolution and spp (scale it down with --set image.width=...).
scene: ../scenes/three_balls.yaml
oracle: {type: analytic}
image: {width: 400, height: 400}
samples: {spp: 8}
sampler: {type: sobol}
executor: {type: serial}
output: {dir: ../out/three_balls}
seed: 0
