# Demo-world learning check: EmbCLIP, which reads only f_img and its goal embedding (no
# detector, no Done gate), 600k env steps (20x its demo budget) on tiny-scale random-init CLIP
# features. Needs the same data as akgvp-base.yaml. About 10 min on one idle core.
world: synthetic
profile: demo
encoder: {name: clip-rn50, weights: random-init, scale: tiny}
navigator: {name: embclip}
train:
  total_steps: 600000
  workers: 1
  threads: 1
  envs_per_worker: 16
  rollout: 10
  lr: 1.0e-3
  val_every: 100000
  checkpoint_every: 100000
eval: {episodes: test}
seed: 0
