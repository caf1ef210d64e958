"""The paper's experiments: Table II (case study), Fig. 10 (kidnapping), a robustness sweep."""
