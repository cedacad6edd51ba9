"""tribodyn: tribo-dynamic simulator of spur gear pairs (Li & Kahraman 2013)."""
__version__ = "0.1.0"
