"""Classical controllers (the MPC baseline)."""
from .mpc import MPCController, MPCWeights, ReferencePath, noisy_pose, thin_waypoints

__all__ = ["MPCController", "MPCWeights", "ReferencePath", "noisy_pose", "thin_waypoints"]
