# The base RunConfig (akgvp/rl/config.py) every spec starts from. Only what differs from the
# RunConfig defaults is written here; the specs add their rows' overrides on top.
encoder: {name: clip-rn50, frozen: true}
navigator: {name: akgvp-base}
train: {lr: 1.0e-4, gamma: 0.99, gae_tau: 1.0, entropy_coef: 0.01, value_coef: 0.5, grad_clip: 100.0}
# evaluation step limits come from the profile (akgvp/profiles.py `eval_steps`: the papers' 100 / 200
# on the 0.25 m grid of the public data, the demo and paper-size; the tiny profile's 0.5 m grid too)
eval: {episodes: test}
# what reports goal objects (Obs.visible, every Done gate, the detection rows): the detector
# pre-trained in-world, as the papers ran Faster R-CNN / DETR; `--detector oracle` for ground truth
detector: learned
