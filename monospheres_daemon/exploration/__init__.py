"""Exploration core (Section V of the paper): viewpoints, next-best-view, graph planning. Pure."""
