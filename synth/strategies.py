"""Imports the built-in strategies so that they register themselves (see `synth.api`)."""

from synth import hill_climbing, latent_search, random_search

__all__ = ["hill_climbing", "latent_search", "random_search"]
