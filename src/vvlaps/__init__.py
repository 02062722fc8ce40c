"""vvlaps: test-time search over Vision-Language-Action policies in LIBERO (VLA, VLAPS, V-VLAPS)."""

__version__ = "0.1.0"
