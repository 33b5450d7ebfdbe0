"""Reinforcement learning: the task suites, evaluation on them, and gymnasium environments."""

__all__: list[str] = []
