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
tag_suffix: ""                      # encoder-tag suffix of the profile's encoder scale: "" (full) | "-tiny"
zones: 8                            # M of the knowledge graphs (the tiny profile's rooms need 4)
jobs: 2                             # runs in parallel (process pool)
