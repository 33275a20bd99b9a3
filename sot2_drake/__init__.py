"""sot2-drake: SOT2-FNNEC (Sun, Zhao & Liu, Entropy 2023) as Drake systems."""

__version__ = "0.1.0"
