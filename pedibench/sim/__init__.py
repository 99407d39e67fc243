"""The MuJoCo world: terrain, friction, disturbances, scene objects. Knows no controller."""
