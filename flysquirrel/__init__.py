"""flysquirrel: a flying-squirrel drone with foldable wings, in simulation (Kang, Lee, Han, IROS 2023)."""

__version__ = "0.1.0"
