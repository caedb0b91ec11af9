"""Controllers: one module per law; `CONTROLLERS` maps a scenario's kind to its builder."""
