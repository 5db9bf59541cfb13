"""Lightning training: the system, the curriculum callback, optimisation, tracking."""
