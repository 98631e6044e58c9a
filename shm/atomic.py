"""Acquire/release atomics on 8-byte words of a shared buffer, from the compiled `shm._atomic`."""

try:
    from shm._atomic import (
        compare_exchange,
        fence_acquire,
        fence_release,
        fence_seq_cst,
        fetch_add,
        load_acquire,
        load_seq_cst,
        store_release,
        store_seq_cst,
    )
except ImportError as exc:  # pragma: no cover - depends on the build step
    raise ImportError(
        "shm._atomic is not built: run `make build` (or `python setup.py build_ext --inplace`)"
    ) from exc

__all__ = [
    "compare_exchange",
    "fence_acquire",
    "fence_release",
    "fence_seq_cst",
    "fetch_add",
    "load_acquire",
    "load_seq_cst",
    "store_release",
    "store_seq_cst",
]
