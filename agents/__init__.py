"""Episodic and deep RL agents that learn throws in any Box action space."""
