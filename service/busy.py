"""A refusal for now as HTTP: the core's Busy and Full (service/batcher.py) as 503 and 429, with
Retry-After. The routes, the jobs and the error handlers share it."""

from __future__ import annotations

from starlette.exceptions import HTTPException

from service.batcher import Busy, Full


def busy_status(busy: Busy) -> int:
    """A refusal for now, as HTTP: 429 where a shared bound is full (the queue, the job store), 503 where
    the server is short for a while (a queue wait past its timeout, a backlog past the deadline, a store
    that does not answer)."""
    return 429 if isinstance(busy, Full) else 503


def busy_error(busy: Busy) -> HTTPException:
    return HTTPException(busy_status(busy), str(busy), headers=busy_headers(busy.retry_after))


def busy_headers(retry_after: int) -> dict[str, str]:
    """A busy answer's headers: Retry-After, and Connection: close. A client that waits the seconds asked
    and then sends on the same idle connection races the server closing it at its keep-alive timeout,
    and loses the request to a reset; on a new connection after the wait there is no race."""
    return {"Retry-After": str(retry_after), "Connection": "close"}
