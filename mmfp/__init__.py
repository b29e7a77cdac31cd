"""Motion Manifold Flow Primitives: text-conditioned motion primitives from a handful of demos."""

__version__ = "0.1.0"
