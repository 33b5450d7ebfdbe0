"""Reinforcement learning: tasks as gymnasium environments, the HPRL meta environment, baselines."""

__all__: list[str] = []
