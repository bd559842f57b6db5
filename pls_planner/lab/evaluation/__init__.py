"""PLS against its baselines on problem sets (:mod:`.variants`, ``pls eval``)."""
