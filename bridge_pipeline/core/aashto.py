"""AASHTO Manual for Bridge Element Inspection: the concrete elements this project uses.

One table for every stage (the synthetic bridges' truth, element labels, the damage
cubes): element type -> (National Bridge Element number, name, quantity unit). Types
without an NBE quantity (diaphragms, wing walls) map to ``(None, None, None)``.
"""

from __future__ import annotations

__all__ = ["AASHTO_ELEMENTS"]

AASHTO_ELEMENTS: dict[str, tuple[int | None, str | None, str | None]] = {
    "deck": (12, "Reinforced Concrete Deck", "sq ft"),
    "slab": (38, "Reinforced Concrete Slab", "sq ft"),
    "girder": (110, "Reinforced Concrete Open Girder/Beam", "ft"),
    "box_girder": (105, "Reinforced Concrete Closed Web/Box Girder", "ft"),
    "column": (205, "Reinforced Concrete Column", "each"),
    "pier_wall": (210, "Reinforced Concrete Pier Wall", "ft"),
    "abutment": (215, "Reinforced Concrete Abutment", "ft"),
    "pier_cap": (234, "Reinforced Concrete Pier Cap", "ft"),
    "railing": (331, "Reinforced Concrete Bridge Railing", "ft"),
    "diaphragm": (None, None, None),
    "wingwall": (None, None, None),
}
