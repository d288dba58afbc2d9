"""autonomy: the paper's three tasks as closed loops (navigate, localize, follow a vessel), perception and
the clicked-pixel tracker, over sim, planning and models (docs/ARCHITECTURE.md)."""
