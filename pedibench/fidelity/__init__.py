"""Fidelity profiles: sensing noise, the state estimator, actuation and the plant between them."""
