# Demo-world learning check: EmbCLIP on in-world pre-trained CLIP features (it reads
# only f_img and its goal embedding: no detector, no Done gate), 600k env steps. Needs the
# pre-trained features of akgvp-base-learned.yaml.
world: synthetic
profile: demo
encoder: {name: clip-rn50, weights: inworld, scale: tiny}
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
