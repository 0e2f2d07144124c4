"""Perception made inside the embedded world (DESIGN "Perception in the embedded world").

corpus (scenes no navigation split uses, labelled from the world) -> the three trainers: ``clip``
(open_clip contrastive), ``imagenet`` (torchvision ResNet, multi-label) and ``detector`` (the
navigators' detector, :mod:`.detector`) -> weights files that ``--weights FILE`` loads, stamped
"pretrained in-world" (:mod:`.checkpoint`) -> the perception report (:mod:`.report`).
"""
