"""monospheres: MonoSpheres monocular exploration daemon."""
