"""One module per CLI stage; shared argument handling below."""

from __future__ import annotations

from flysquirrel.errors import ConfigError


def set_threads(threads: int | None) -> None:
    """Apply a `--threads` flag: torch's intra-op threads (None keeps torch's default)."""
    if threads is None:
        return
    if threads < 1:
        raise ConfigError(f"--threads must be >= 1, got {threads}")
    import torch

    torch.set_num_threads(threads)
