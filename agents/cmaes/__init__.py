from agents.cmaes.cmaes import CMAES, CMAESConfig

__all__ = ["CMAES", "CMAESConfig"]
