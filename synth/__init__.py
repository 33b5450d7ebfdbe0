"""Program synthesis: datasets, the program-embedding VAE, and the search strategies."""

__all__: list[str] = []
