"""Baseline charts reconstructed from section IV of the paper."""
