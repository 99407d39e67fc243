"""Robot facts (spec: names, poses, gains) and the URDF-built Pinocchio/MuJoCo model."""
