# Quickstart: small and fast, rendered by `make demo` (the analytic tracer, 2-D scene)
# with the kdpar sampler on a process pool of all cores.
scene: ../scenes/quickstart.yaml
oracle: {type: analytic}
image: {width: 256, height: 192}
samples: {spp: 4}
sampler: {type: kdpar}
executor: {type: process}
output: {dir: ../out/quickstart}
seed: 0
regression:
  reference: refs/scenes/quickstart_64.exr
  overrides: {image.width: 64, image.height: 64, samples.spp: 64, executor.type: serial}
  metric: relmse
  max: 2.3e-05   # 1.5 x kdpar's worst of 16 seeds (docs/regression_bounds.md)
  reference_spp: 1024
