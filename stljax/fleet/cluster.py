"""Dask clusters for fleet verification: a client from ``--cluster``, the stream of finished
tasks, and the workers that left during a run.

``local`` or ``local:N`` starts a `dask.distributed.LocalCluster` of N worker processes (one
thread each: the tasks' JAX work is single-process), ``tcp://host:8786`` connects to a running
scheduler. Dask recomputes the tasks of a worker that dies (up to its
``distributed.scheduler.allowed-failures`` deaths per task, 3 by default); the scheduler's
event log says which workers left and what they were running (`lost_workers`).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

__all__ = ["ClusterError", "as_completed", "connect", "lost_workers", "parse_cluster"]


class ClusterError(ValueError):
    """A ``--cluster`` value that is not ``local[:N]`` or a scheduler address, or a scheduler
    that cannot be reached."""


def require_dask():
    """The `distributed` module, or ImportError naming the extra that installs it."""
    try:
        import distributed
    except ImportError:  # pragma: no cover - the test extra installs it
        raise ImportError("a cluster needs dask: pip install 'stlkit[fleet]'") from None
    return distributed


def parse_cluster(text: str) -> tuple[str, int | str]:
    """``("local", N)`` (N: worker processes; default the CPU count) or ``("scheduler",
    address)``.

    Raises:
        ClusterError: anything else, or N not a positive integer.
    """
    text = text.strip()
    if text == "local" or text.startswith("local:"):
        count = text[len("local:"):] if ":" in text else ""
        if not count:
            return "local", os.cpu_count() or 1
        if not count.isdigit() or int(count) < 1:
            raise ClusterError(f"--cluster {text}: the worker count must be a positive "
                               "integer, as in local:4")
        return "local", int(count)
    if "://" in text and text.split("://", 1)[1]:
        return "scheduler", text
    raise ClusterError(f"--cluster {text!r}: use local, local:N (N worker processes) or a "
                       "scheduler address such as tcp://host:8786")


@contextlib.contextmanager
def connect(kind: str, value: int | str, *, timeout: float = 30.0) -> Iterator[object]:
    """A `distributed.Client` for `parse_cluster`'s answer; a local cluster is closed on
    exit, a remote scheduler is only disconnected from.

    Raises:
        ClusterError: the scheduler cannot be reached within ``timeout`` seconds.
    """
    distributed = require_dask()
    if kind == "local":
        cluster = distributed.LocalCluster(
            n_workers=int(value), threads_per_worker=1, processes=True,
            dashboard_address=":0", silence_logs=50,
        )
        try:
            with distributed.Client(cluster) as client:
                yield client
        finally:
            cluster.close()
        return
    try:
        client = distributed.Client(value, timeout=timeout)
    except (OSError, TimeoutError) as exc:
        raise ClusterError(f"--cluster {value}: cannot reach the scheduler ({exc})") from None
    with client:
        yield client


def as_completed(futures) -> Iterator[object]:
    """The futures in the order they finish."""
    return require_dask().as_completed(futures)


def lost_workers(client, *, since: float, keys: set[str]) -> list[str]:
    """One note per worker that left after ``since`` (a `time.time`) while it held some of
    ``keys``: the tasks Dask recomputed elsewhere."""
    try:
        events = client.get_events("all")
    except Exception:  # noqa: BLE001 - an older scheduler: no event log, nothing to say
        return []
    notes = []
    for stamp, message in events:
        if stamp < since or not isinstance(message, dict):
            continue
        if message.get("action") != "remove-worker":
            continue
        held = {str(k) for k in message.get("processing-tasks", ())} | {
            str(k) for k in message.get("lost-computed-tasks", ())
        }
        ours = held & keys
        if not ours and message.get("expected"):
            continue
        notes.append(
            f"worker {message.get('worker', '?')} left during the run; its {len(ours)} "
            f"unfinished task{'s' if len(ours) != 1 else ''} were recomputed on the other "
            "workers (every trajectory's result was taken once)"
        )
    return notes
