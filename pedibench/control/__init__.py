"""The controller protocol and registry, plus the primitives every controller shares (stand, stance, landing)."""
