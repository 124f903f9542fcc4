"""Life-cycle states of a 2D track (:mod:`polycepta.tracking.tracker`)."""

TENTATIVE, TRACKED, LOST = 0, 1, 2
