"""Threaded decoding: items decoded a batch at a time on a few threads, handed out in order."""
from __future__ import annotations

import os
from collections.abc import Iterator

#: Frames each decoding thread decodes per batch; a batch's frames are held until handed out.
FRAMES_PER_WORKER = 8


def default_workers() -> int:
    """Decoding threads: one per core, up to 8."""
    return max(1, min(8, os.cpu_count() or 1))


def decode_batches(items: list, decode, workers: int) -> Iterator:
    """``decode(item)`` for each item, in order: ``FRAMES_PER_WORKER * workers`` items at a time,
    decoded on ``workers`` threads, then yielded.

    A batch is decoded while the consumer waits, not while it works: Open3D's integration already
    keeps every core busy (its TBB threads), so decoding beside it would compete for them.
    """
    if workers < 1 or len(items) < 2:
        yield from map(decode, items)
        return
    from concurrent.futures import ThreadPoolExecutor

    size = FRAMES_PER_WORKER * workers
    pool = ThreadPoolExecutor(workers, thread_name_prefix="decode")
    try:
        for start in range(0, len(items), size):
            yield from pool.map(decode, items[start:start + size])
    finally:  # interrupted (Ctrl-C, a bad frame): the batch's frames not yet started are dropped
        pool.shutdown(wait=True, cancel_futures=True)
