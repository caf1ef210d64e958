"""Evaluation against ground truth: trajectory metrics and relations."""
