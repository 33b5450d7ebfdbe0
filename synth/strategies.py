"""Imports the built-in strategies so that they register themselves (see `synth.api`)."""

__all__: list[str] = []
