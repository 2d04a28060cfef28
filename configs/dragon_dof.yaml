# dragon_dof at the paper's resolution and spp (scale it down with --set image.width=...).
scene: ../scenes/dragon_dof.yaml
oracle: {type: analytic}
image: {width: 300, height: 300}
samples: {spp: 4}
sampler: {type: kdpar}
executor: {type: process}
output: {dir: ../out/dragon_dof}
seed: 0
regression:
  reference: refs/scenes/dragon_dof_96.exr
  overrides: {image.width: 96, image.height: 96, samples.spp: 32, executor.type: serial}
  metric: relmse
  max: 0.0012   # 1.5 x kdpar's worst of 16 seeds (docs/regression_bounds.md)
  reference_spp: 1024
