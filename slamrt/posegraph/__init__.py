"""Pose graphs: nodes, edges, closure pools, g2o files and the optimizer."""
