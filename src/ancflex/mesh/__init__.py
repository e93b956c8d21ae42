"""Mesh builders: nodes with coordinate kinds, element blocks, named node sets."""
from .base import ElementBlock, Mesh
from .plate import cylindrical_panel, rectangular_plate

__all__ = ["ElementBlock", "Mesh", "cylindrical_panel", "rectangular_plate"]
from .lines import bathe_bolourchi_arc, circular_arc, curved_line, net, straight_line

__all__ += ["bathe_bolourchi_arc", "circular_arc", "curved_line", "net", "straight_line"]
