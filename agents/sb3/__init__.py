from agents.sb3.sb3 import SB3_ALGORITHMS, SB3Agent, SB3Config

__all__ = ["SB3_ALGORITHMS", "SB3Agent", "SB3Config"]
