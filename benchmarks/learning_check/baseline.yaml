# Demo-world learning check: the Zhu-style Baseline, which has no Done gate, 100k env
# steps on tiny-scale random-init CLIP features (the demo budget of its rows in Tables I/II).
# Needs the same data as akgvp-base.yaml.
world: synthetic
profile: demo
encoder: {name: clip-rn50, weights: random-init, scale: tiny}
navigator: {name: baseline}
train:
  total_steps: 100000
  workers: 1
  threads: 1
  envs_per_worker: 16
  rollout: 10
  lr: 1.0e-3
  val_every: 25000
  checkpoint_every: 25000
eval: {episodes: test}
seed: 0
