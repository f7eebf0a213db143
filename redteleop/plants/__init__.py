"""Plants: what the controller drives. A plant owns the hidden operator and environment
forces; the controller gets (t, q, v) and nothing else."""

from .euler import Plant, semi_implicit_euler

__all__ = ["Plant", "semi_implicit_euler"]
