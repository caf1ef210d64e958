"""The shipped charts: slam.scxml (the paper's Fig. 8), localization.scxml (localization only in a
saved atlas, which it never changes) and the baselines (Figs. 3-7)."""
