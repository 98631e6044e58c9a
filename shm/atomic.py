"""Acquire/release atomics on 8-byte words of a shared buffer, from the compiled `shm._atomic`."""

try:
    from shm._atomic import (
        commit_publish,
        compare_exchange,
        exchange,
        fence_acquire,
        fence_release,
        fence_seq_cst,
        fetch_add,
        fetch_and,
        fetch_or,
        load_acquire,
        load_seq_cst,
        snapshot_header,
        store_release,
        store_seq_cst,
    )
except ImportError as exc:  # pragma: no cover - depends on the build step
    raise ImportError(
        "shm._atomic is not built: run `make build` (or `python setup.py build_ext --inplace`)"
    ) from exc

__all__ = [
    "commit_publish",
    "compare_exchange",
    "exchange",
    "fence_acquire",
    "fence_release",
    "fence_seq_cst",
    "fetch_add",
    "fetch_and",
    "fetch_or",
    "load_acquire",
    "load_seq_cst",
    "snapshot_header",
    "store_release",
    "store_seq_cst",
]
