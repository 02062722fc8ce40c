"""Value heads: an MLP on the VLA's readout that predicts the Monte Carlo return (V-VLAPS)."""

from vvlaps.value.model import ValueHead, load_value_head, save_value_head

__all__ = ["ValueHead", "load_value_head", "save_value_head"]
