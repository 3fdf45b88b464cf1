"""Simulator: worlds, sparse monocular VIO sensor model, dynamics, metrics, SITL vehicle."""
