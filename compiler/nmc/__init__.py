"""nmc: the nm model compiler (parse -> elaborate -> check -> IR -> C)."""
# nm's one version: pyproject.toml and CMakeLists.txt read it from here. It
# is pre-1.0 because the model descriptor still changes incompatibly; the
# minor number counts its layouts so far (NM_ABI_VERSION 13).
__version__ = "0.13.0"
