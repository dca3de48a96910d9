"""redres recorder node: records the launch's graph to an MCAP bag (``redres_recorder``)."""
