"""The colours a plan is shown in (RGB in [0, 1]), the same in the PNG and the browser view."""

CLOUD = (0.55, 0.55, 0.55)
BEST = (0.85, 0.10, 0.10)  # the best-ranked grasp
OTHERS = (0.10, 0.45, 0.85)


def grasp_colour(rank: int) -> tuple[float, float, float]:
    """The colour of the grasp ranked ``rank`` (0: the best)."""
    return BEST if rank == 0 else OTHERS
