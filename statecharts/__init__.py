"""The shipped charts: slam.scxml (the paper's Fig. 8) and the baselines (Figs. 3-7)."""
