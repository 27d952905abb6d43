"""nfmp: Neural Field Movement Primitives for joint modelling of scenes and motions."""

__version__ = "0.1.0"
