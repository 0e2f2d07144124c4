# Parameters of `dvc repro` (see docs/harness.md). Defaults: the demo profile on the embedded
# synthetic world with random-init encoders, because no pretrained weights can be downloaded here.
# The real thing:
#   dvc exp run -S profile=paper-size -S world=thor -S "scenes_cmd=scenes collect --backend thor" \
#               -S weights=openai -S imagenet_weights=IMAGENET1K_V2
profile: demo
world: synthetic
scenes_cmd: scenes build            # how the world's scenes are made (synthetic: build; thor: collect)
weights: random-init                # CLIP RN50: random-init | openai | a weights file
imagenet_weights: random-init       # ImageNet RN50: random-init | IMAGENET1K_V2 | a weights file
# Encoder architecture of the demo: with random-init weights (the only ones here) a full RN50's
# features carry no more meaning than the narrow net's, and cost ~45 min of a 2-core CPU per
# encoder (benchmarks/features.py); `-S encoder_scale=full -S tag_suffix=` for the paper's RN50.
encoder_scale: tiny                 # tiny | full | auto (the profile's)
tag_suffix: "-tiny"                 # encoder-tag suffix matching encoder_scale: "-tiny" (tiny) | "" (full)
detector: oracle                    # detections of Baseline/HOZ/L-sTDE/AKGVP-released: oracle (ground truth) | none | learned (dvc stage pretrain@detector)
zones: auto                         # M of the knowledge graphs; auto = the profile's (8; tiny: 4, its rooms are small)
jobs: 2                             # runs in parallel (process pool)
