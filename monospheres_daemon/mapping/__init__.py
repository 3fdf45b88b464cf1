"""Sphere-map mapping core (Section IV of the paper): pure, synchronous, no I/O."""
