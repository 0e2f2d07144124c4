"""akgvp.graph: the continuous zone knowledge graph and the high-level controller (paper III-B, III-C).

observe (eq. 1, detector seam) -> zones (K-means, eq. 2, eq. 3) -> align (Kuhn-Munkres merge) ->
artifact (save/load) -> planner (max-product next hops), adapt (eq. 4), gcn -> controller;
discrete = the HOZ one-hot variant; build + cli = ``akgvp graph build``; draw = pictures.
See docs/graph.md for every choice.
"""
