from agents.power.power import PoWER, PoWERConfig

__all__ = ["PoWER", "PoWERConfig"]
