"""Application layer: the ``fes`` CLI, the host-side device model (profiles,
limits, dose figures) and the stimulator client facade."""
