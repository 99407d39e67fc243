"""Model-based controllers (installed as ``pedibench.baselines``); each module depends only on the core API."""
