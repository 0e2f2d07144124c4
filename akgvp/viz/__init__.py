"""akgvp.viz: Rerun recordings of evaluated episodes (:mod:`.record`, :mod:`.compare`), the
paper's Figure 3 (:mod:`.figure3`), failure detection (:mod:`.failures`), maps and zones
(:mod:`.scenemap`, :mod:`.zones`) and the ``akgvp viz`` / ``akgvp figure3`` commands (:mod:`.cli`)."""
