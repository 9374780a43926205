"""Hand classes and their drawing colours (SPEC §1), shared by every part of the project."""

HAND_CLASSES: tuple[str, ...] = ("my_left", "my_right", "your_left", "your_right")
"""EgoHands order. Detector label ``i + 1`` is ``HAND_CLASSES[i]``; label 0 is background."""

# EgoHands' metadata.mat spells the classes without the underscore.
EGOHANDS_FIELDS: tuple[str, ...] = ("myleft", "myright", "yourleft", "yourright")

# The paper's colours (RGB): red my_left, blue my_right, green your_left, cyan your_right.
HAND_COLORS_RGB: dict[str, tuple[int, int, int]] = {
    "my_left": (255, 0, 0),
    "my_right": (0, 0, 255),
    "your_left": (0, 200, 0),
    "your_right": (0, 255, 255),
}

# Horizontal flip swaps left and right of the same person.
FLIP_SWAP: dict[str, str] = {
    "my_left": "my_right",
    "my_right": "my_left",
    "your_left": "your_right",
    "your_right": "your_left",
}

REFERENCE_SIZE: tuple[int, int] = (1280, 720)
"""(width, height) of the paper's pixel plane; metrics scale every box to it."""

TASKS: tuple[str, ...] = ("clear_table", "push_trivet")
ARMS: tuple[str, ...] = ("left", "right")
JOINTS: tuple[str, ...] = ("s0", "s1", "e0", "e1", "w0", "w1", "w2")


def label_of(name: str) -> int:
    """Detector label (1..4) of a hand class name."""
    return HAND_CLASSES.index(name) + 1
