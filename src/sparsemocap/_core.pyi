"""Type stub of the compiled module sparsemocap._core (private)."""

__version__: str
