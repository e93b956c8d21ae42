"""The mesh container every builder returns."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError


@dataclass
class ElementBlock:
    """Elements of one family on a mesh.

    Attributes
    ----------
    family : str
        ``"plate"``, ``"cable"`` or ``"beam3d"``.
    nodes : ndarray of int, shape (nel, nnodes)
        Mesh node indices of each element.
    kinds : tuple of str
        For each of the family's coordinate kinds (``dofnames``), the node kind it uses.  A net
        node carries ``r, r_x, r_y``: cables along x use ``("r", "r_x")``, cables along y use
        ``("r", "r_y")`` as their axial gradient, so crossings share positions only.
    size : ndarray
        Element lengths in the parameter space: (nel, 2) for plates, (nel,) for lines.
    """

    family: str
    nodes: np.ndarray
    kinds: tuple[str, ...]
    size: np.ndarray


@dataclass
class Mesh:
    """Nodes with reference coordinates per kind, element blocks and named node sets.

    Attributes
    ----------
    dim : int
    kinds : tuple of str
        Coordinate kinds of every node, e.g. ``("r", "r_x", "r_y", "r_xy")``.
    coords : ndarray, shape (nnode, len(kinds), dim)
        Reference nodal coordinates (positions and gradients).
    blocks : list of ElementBlock
    node_sets : dict of str to ndarray of int
    """

    dim: int
    kinds: tuple[str, ...]
    coords: np.ndarray
    blocks: list[ElementBlock]
    node_sets: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.coords = np.asarray(self.coords, dtype=float)
        if self.coords.ndim != 3 or self.coords.shape[1:] != (len(self.kinds), self.dim):
            raise InputError(f"mesh coords must have shape (nnode, {len(self.kinds)}, {self.dim}), "
                             f"got {self.coords.shape}")
        if not np.all(np.isfinite(self.coords)):
            raise InputError("mesh coords contain NaN or infinite values")
        nn = self.coords.shape[0]
        for blk in self.blocks:
            if blk.nodes.size and (blk.nodes.min() < 0 or blk.nodes.max() >= nn):
                raise InputError(f"mesh block '{blk.family}' refers to a node outside 0..{nn - 1}")
            for k in blk.kinds:
                if k not in self.kinds:
                    raise InputError(f"mesh block '{blk.family}' uses kind '{k}' that the nodes lack "
                                     f"(nodes carry {self.kinds})")
        for name, ids in self.node_sets.items():
            self.node_sets[name] = np.asarray(ids, dtype=int).ravel()

    @property
    def nnode(self) -> int:
        return self.coords.shape[0]

    def positions(self) -> np.ndarray:
        """Reference node positions, shape (nnode, dim)."""
        return self.coords[:, self.kinds.index("r"), :]

    def select(self, predicate) -> np.ndarray:
        """Node indices whose reference position ``x`` satisfies ``predicate(x) -> bool array``."""
        ids = np.flatnonzero(np.asarray(predicate(self.positions()), dtype=bool))
        return ids
