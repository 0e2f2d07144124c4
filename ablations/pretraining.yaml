# Table III: pre-training of the aligned encoder (ImageNet / CLIP) x frozen or trained in the loop.
# Rows are AKGVP (CI), the navigator of the paper's CLIP-frozen row (76.78 = Table I's CI).
family: pretraining
table: III
title: Ablation of the pre-training of the aligned encoder
world: synthetic
profile: demo
weights: {clip-rn50: inworld, imagenet-rn50: inworld}   # pre-trained on the in-world corpus (akgvp pretrain); "pretrained" = openai / IMAGENET1K_V2 (no download here)
seeds: [0, 1, 2]
base: ../experiments/base.yaml
defaults:
  navigator: {name: akgvp-ci, options: {done_gate: true}}   # released action_at_scale
budget:
  tiny:        # the test suite: a wiring check, not a learning one (why: docs/harness.md, "Budgets")
    train: {total_steps: 300, workers: 1, envs_per_worker: 1, rollout: 5, lr: 1.0e-2, entropy_coef: 0.05, val_every: 150, checkpoint_every: 150}
    eval: {batch: 32, max_steps: 30, max_steps_living_room: 30}
  demo:        # dvc repro on a 2-core laptop: all four tables x 3 seeds (why: docs/harness.md, "Budgets")
    train: {total_steps: 100000, workers: 1, envs_per_worker: 16, rollout: 10, lr: 1.0e-3, max_episode_steps: 100, val_every: 20000, checkpoint_every: 20000}
    eval: {batch: 64}
  paper-size:  # the paper: 6 M episodes x 30 steps, 12 A3C workers
    train: {total_steps: 180000000, workers: 12, envs_per_worker: 1, val_every: 1000000, checkpoint_every: 500000}
columns: [Pre-training, Frozen]
variants:
  - name: ImageNet, frozen
    reference: ImageNet, frozen
    columns: {Pre-training: ImageNet, Frozen: "yes"}
    overrides: {encoder: {name: imagenet-rn50, frozen: true}}
  - name: CLIP, frozen
    reference: CLIP, frozen
    columns: {Pre-training: CLIP, Frozen: "yes"}
    overrides: {encoder: {name: clip-rn50, frozen: true}}
# The paper's "frozen: no" rows (ImageNet/CLIP trained in the loop) need the encoder inside the
# A3C graph; the trainer refuses `encoder.frozen: false` until that lands (akgvp.rl.train), so the
# rows are not listed here rather than silently run frozen. Their paper numbers stay in the
# reference column of the table.
  - name: ImageNet, trained
    reference: ImageNet, trained
    columns: {Pre-training: ImageNet, Frozen: "no"}
    overrides: {encoder: {name: imagenet-rn50, frozen: false}}
    budget: &unfrozen   # the trunk runs forward + backward at every step (akgvp/policy/unfrozen.py)
      tiny: {train: {total_steps: 64}}
      demo: {train: {total_steps: 6000, val_every: 6000, checkpoint_every: 2000}}
  - name: CLIP, trained
    reference: CLIP, trained
    columns: {Pre-training: CLIP, Frozen: "no"}
    overrides: {encoder: {name: clip-rn50, frozen: false}}
    budget: *unfrozen
