"""nmc: the nm model compiler (parse -> elaborate -> check -> IR -> C)."""
__version__ = "0.1.0"
