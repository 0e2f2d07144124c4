# Table IV: the inputs of the low-level controller switched off one by one (AKGVP (CI);
# the row "all four", everything on, is Table I's AKGVP (CI): 76.78; two diagnostic rows of ours follow).
family: components
table: IV
title: Ablation of the components of the low-level controller's input
world: synthetic
profile: demo
weights: {clip-rn50: inworld, imagenet-rn50: inworld}   # pre-trained on the in-world corpus (akgvp pretrain); "pretrained" = openai / IMAGENET1K_V2 (no download here)
seeds: [0, 1, 2]
budget:
  tiny:        # the test suite: a wiring check, not a learning one (why: docs/harness.md, "Budgets")
    train: {total_steps: 300, workers: 1, envs_per_worker: 1, rollout: 5, lr: 1.0e-2, entropy_coef: 0.05, val_every: 150, checkpoint_every: 150}
    eval: {batch: 32, max_steps: 30, max_steps_living_room: 30}
  demo:        # dvc repro on a 2-core laptop: all four tables x 3 seeds (why: docs/harness.md, "Budgets")
    train: {total_steps: 100000, workers: 1, envs_per_worker: 16, rollout: 10, lr: 1.0e-3, max_episode_steps: 100, val_every: 20000, checkpoint_every: 20000}
    eval: {batch: 64}
  paper-size:  # the paper: 6 M episodes x 30 steps, 12 A3C workers
    train: {total_steps: 180000000, workers: 12, envs_per_worker: 1, val_every: 1000000, checkpoint_every: 500000}
base: ../experiments/base.yaml
defaults:
  navigator: {name: akgvp-ci, options: {done_gate: true}}   # released action_at_scale
columns: [f_img, f_obj, f_gra, f_act]
variants:
  - name: f_obj only
    reference: obj
    columns: {f_img: "no", f_obj: "yes", f_gra: "no", f_act: "no"}
    overrides: {navigator: {options: {use_img: false, use_obj: true, use_gra: false, use_act: false}}}
  - name: f_img only
    reference: img
    columns: {f_img: "yes", f_obj: "no", f_gra: "no", f_act: "no"}
    overrides: {navigator: {options: {use_img: true, use_obj: false, use_gra: false, use_act: false}}}
  - name: f_img + f_obj
    reference: img+obj
    columns: {f_img: "yes", f_obj: "yes", f_gra: "no", f_act: "no"}
    overrides: {navigator: {options: {use_img: true, use_obj: true, use_gra: false, use_act: false}}}
  - name: f_img + f_obj + f_gra
    reference: img+obj+gra
    columns: {f_img: "yes", f_obj: "yes", f_gra: "yes", f_act: "no"}
    overrides: {navigator: {options: {use_img: true, use_obj: true, use_gra: true, use_act: false}}}
  - name: all four
    reference: img+obj+gra+act
    columns: {f_img: "yes", f_obj: "yes", f_gra: "yes", f_act: "yes"}
    overrides: {navigator: {options: {use_img: true, use_obj: true, use_gra: true, use_act: true}}}
# Diagnostics (ours, labelled so in the table; not rows of the paper):
  - name: Random walk + Done gate
    reference: null
    diagnostic: true   # uniform moves, Done exactly when the detector reports the target: the
                       # share of SR the shared Done gate and detector give with no navigation
    columns: {f_img: "—", f_obj: "—", f_gra: "—", f_act: "—"}
    overrides: {navigator: {name: random-walk-gated, options: {}}}
    budget:   # nothing to learn
      tiny: {train: {total_steps: 30}}
      demo: {train: {total_steps: 30}}
      paper-size: {train: {total_steps: 30}}
  - name: AKGVP (Base), no gate (paper text)
    reference: null
    diagnostic: true   # AKGVP-Base as the paper's text describes it: no Done gate (the released
                       # code's action_at_scale, which every other row has); Done learnt from reward
    columns: {f_img: "yes", f_obj: "yes", f_gra: "yes", f_act: "yes"}
    overrides: {navigator: {name: akgvp-base, options: {done_gate: false}}}
