"""TALOS ball throwing with Cartesian DMPs, as a Gymnasium environment.

Importing the package registers its Gymnasium ids and nothing else.
"""

from throwing_env.cdmp import CDMP, CDMPConfig, CDMPParams, Trajectory
from throwing_env.layout import PlanarPose, PlanarThrowLayout

__all__ = ["CDMP", "CDMPConfig", "CDMPParams", "PlanarPose", "PlanarThrowLayout", "Trajectory"]
__version__ = "0.1.0"
